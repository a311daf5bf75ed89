"""The navigation board: commands in, 60-byte frames out, built from the plant's state word by
word per the table of ardrone2.md ("Navigation board"), with noise, biases and fault modes."""

from __future__ import annotations

import random
import struct
from dataclasses import dataclass, field

import numpy as np

from . import facts

FAULTS = ("silence", "garbage", "frozen", "badsum", "flood", "tilt90")
# unverified: chosen. "A stream that never pauses": frames at 20 times the normal rate.
FLOOD_FACTOR = 20


def checksum(words) -> int:
    """The sum, modulo 2^16, of words 1..28 (fact: ardrone2.md)."""
    return sum(words[1:29]) & 0xFFFF


def calibration_reply() -> bytes:
    """The 22-byte big-endian BMP180 calibration (fact: ardrone2.md, values chosen)."""
    fmt = ">" + "".join(
        "H" if i in facts.UNSIGNED_CALIBRATION else "h"
        for i in range(len(facts.BMP180_CALIBRATION))
    )
    return struct.pack(fmt, *facts.BMP180_CALIBRATION)


def swap16(v: int) -> int:
    return ((v & 0xFF) << 8) | ((v >> 8) & 0xFF)


def raw_sonar(height: float) -> int | None:
    """Sonar counts of a range: height / 0.00047 + 880, below 2.2 m (fact: ardrone2.md)."""
    if not 0.0 <= height < facts.SONAR_MAX_M:
        return None
    return int(round(height / facts.SONAR_M_PER_COUNT)) + facts.SONAR_OFFSET


@dataclass
class NavBoard:
    seed: int = 1
    errors: list[str] = field(default_factory=list)
    commands: list[tuple[int, int]] = field(default_factory=list)
    streaming: bool = True  # the stock system left it streaming (unverified: chosen)
    seen_stop: bool = False
    in_reset: bool = False
    seq: int = 0
    fault: str | None = None
    frames_sent: int = 0
    sonar_raw: int = facts.SONAR_OFFSET
    # The sequence number of the first frame after the first start command (None: the count
    # simply goes on). Lets a test place the 65535 -> 0 wrap where it wants it.
    seq_at_start: int | None = None

    def __post_init__(self):
        self.rng = np.random.default_rng(self.seed)
        self.gauss = random.Random(self.seed).gauss
        self.replies: list[tuple[int, bytes]] = []

    # -- commands ---------------------------------------------------------------------------------
    def set_reset(self, held: bool) -> None:
        """GPIO 177 (fact: ardrone2.md: high = running). Out of reset the board waits for a
        start command (unverified: chosen)."""
        if held and not self.in_reset:
            self.streaming = False
            self.seen_stop = False
        self.in_reset = held

    def receive(self, t: int, data: bytes) -> None:
        for b in data:
            self.commands.append((t, b))
            when = f"t={t * 1e-9:.3f}"
            if self.in_reset:
                self.errors.append(f"{when}: command 0x{b:02X} while held in reset (pin 177)")
                continue
            if b == facts.CMD_NAV_STOP:
                self.streaming = False
                self.seen_stop = True
            elif b == facts.CMD_NAV_CALIB:
                self.replies.append((t + 1_000_000, calibration_reply()))
            elif b == facts.CMD_NAV_START:
                if not self.seen_stop:
                    self.errors.append(f"{when}: start 0x01 without a stop 0x02 first")
                self.streaming = True
                if self.seq_at_start is not None:
                    self.seq = (self.seq_at_start - 1) & 0xFFFF
                    self.seq_at_start = None
            else:
                self.errors.append(f"{when}: unknown navboard command 0x{b:02X}")

    # -- frames ------------------------------------------------------------------------------
    def frame(self, plant) -> bytes:
        """One 60-byte frame of the plant's state now."""
        rng = self.rng
        w = [0] * 30
        w[facts.W_SIZE] = facts.FRAME_SIZE_WORD
        if self.fault != "frozen":
            self.seq = (self.seq + 1) & 0xFFFF
        w[facts.W_SEQ] = self.seq
        f_body = plant.specific_force_body()  # x forward, y left, z up
        rate = np.asarray(plant.w, dtype=float)
        if self.fault == "tilt90":
            # Raw data of a nose pointing straight up and pitching up fast.
            f_body = np.array([plant.vehicle.g, 0.0, 0.0])
            rate = np.array([0.0, -8.0, 0.0])
        gauss = self.gauss
        f_body, rate = f_body.tolist(), rate.tolist()
        for i in range(3):
            acc = (
                facts.ACC_NEUTRAL
                + f_body[i] / facts.G0 * facts.ACC_LSB_PER_G
                + facts.ACC_BIAS_COUNTS[i]
                + gauss(0.0, facts.ACC_NOISE_COUNTS)
            )
            gyro = (
                rate[i] / facts.DEG * facts.GYRO_LSB_PER_DPS
                + facts.GYRO_BIAS_COUNTS[i]
                + gauss(0.0, facts.GYRO_NOISE_COUNTS)
            )
            w[facts.W_ACC + i] = min(max(round(acc), 0), 4095)  # 12-bit ADC
            w[facts.W_GYRO + i] = min(max(round(gyro), -32768), 32767) & 0xFFFF
        w[facts.W_TEMP_ACC], w[facts.W_TEMP_GYRO] = facts.TEMP_ACC, facts.TEMP_GYRO
        new_echo = self.frames_sent % facts.SONAR_EVERY_N_FRAMES == 0
        if new_echo:
            raw = raw_sonar(plant.height())
            if raw is not None:
                self.sonar_raw = int(raw + round(gauss(0.0, facts.SONAR_NOISE_COUNTS)))
            else:
                new_echo = False
        w[facts.W_SONAR] = (self.sonar_raw & 0x7FFF) | (facts.SONAR_NEW_ECHO if new_echo else 0)
        # Echo details (11-18), sum of echoes (19-20), gradient, echo init: plausible constants.
        w[11:19] = [120, 900, 3, self.sonar_raw & 0x7FFF, 40, 2000, 1800, 1]
        w[19], w[20] = 0x4E20, 0x0001
        w[facts.W_GRADIENT] = (-25) & 0xFFFF
        w[facts.W_ECHO_INIT] = 1
        up = int(facts.BMP180_UP + facts.BMP180_UP_PER_M * plant.p[2])
        w[facts.W_PRESSURE] = swap16(up & 0xFFFF)  # bytes 0 and 1 swapped
        w[facts.W_PRESSURE + 1] = (up >> 16) & 0xFFFF
        w[facts.W_PRESSURE_TEMP] = swap16(facts.BMP180_UT)
        mag = plant_mag(plant)
        for i, axis in enumerate((1, 0, 2)):  # magnetometer y, x, z in that order
            w[facts.W_MAG + i] = int(round(mag[axis])) & 0xFFFF
        w[facts.W_CHECKSUM] = checksum(w)
        if self.fault == "badsum":
            w[facts.W_CHECKSUM] = (w[facts.W_CHECKSUM] + 1) & 0xFFFF
        self.frames_sent += 1
        out = struct.pack("<30H", *w)
        if self.fault == "garbage":
            out = bytes(rng.integers(0, 256, facts.FRAME_LEN, dtype=np.uint8))
        return out


def plant_mag(plant):
    """The Earth's field in the raw frame (unverified: chosen axes and values)."""
    from .plant import rotation

    R = rotation(plant.q)
    return (R.T @ np.array(facts.MAG_FIELD_COUNTS)).tolist()


def parse_frame(data: bytes) -> dict:
    """Decode a frame by the table: the emulator's own client of its frames (tests)."""
    w = struct.unpack("<30H", data)
    s16 = [v - 65536 if v >= 32768 else v for v in w]
    up = swap16(w[facts.W_PRESSURE]) | (w[facts.W_PRESSURE + 1] << 16)
    return {
        "size": w[0],
        "seq": w[1],
        "acc": w[2:5],
        "gyro": s16[5:8],
        "sonar": w[10],
        "gradient": s16[21],
        "pressure": up,
        "pressure_temp": swap16(w[25]),
        "mag_yxz": s16[26:29],
        "checksum": w[29],
        "checksum_ok": checksum(w) == w[29],
    }

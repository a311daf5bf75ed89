"""The virtual AR.Drone 2.0: its boards on pseudo-terminals, its GPIO and clock behind the
interposer (shim.c), and the firmware run as a child process on them, unchanged.

Virtual time: the firmware's clock moves only when it waits (clock_nanosleep, or poll with a
timeout). Each wait reaches the emulator as "advance to T"; the emulator first takes every byte
the firmware wrote, then runs the plant and writes every frame and reply due up to T (or up to
the first one, for a poll), and answers with the time reached. The run is deterministic and
costs no real time for the 2 s cut-out reset or the calibration.
"""

from __future__ import annotations

import contextlib
import heapq
import os
import signal
import socket
import struct
import subprocess
import termios
import time
import tty
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import facts
from .gpio import Gpio
from .motorboard import MotorBoard
from .navboard import FLOOD_FACTOR, NavBoard
from .plant import Bench, Plant

OP_HELLO, OP_GPIO_DIR, OP_GPIO_READ, OP_GPIO_WRITE, OP_ADVANCE = 1, 2, 3, 4, 5
FLAG_VIRTUAL_CLOCK, FLAG_STRIP_NONBLOCK = 1, 2
REQUEST = struct.Struct("<iiiiq")
REPLY = struct.Struct("<iiq")
T0_NS = 1_000 * 1_000_000_000  # the virtual clock starts at 1000 s
PLANT_DT_NS = 2_500_000  # 2.5 ms steps of the plant (RK4), two per frame
FRAME_NS = int(facts.FRAME_PERIOD_S * 1e9)
SAMPLE_EVERY_NS = 5_000_000  # the record of the plant, at 200 Hz


def _exe_sha256(pid: int) -> str | None:
    """The hash of the file a process runs: what flew, whatever path it was started by."""
    import hashlib

    try:
        return hashlib.sha256(Path(f"/proc/{pid}/exe").read_bytes()).hexdigest()
    except OSError:
        return None


@dataclass
class Event:
    """Something the scenario does at a virtual time: operator bytes, a fault, a push."""

    t: float  # s since the start of the run, or since `after`
    kind: str  # "stdin", "nav-fault", "block-motor", "kick", "call"
    value: object = None
    after: str | None = None  # "init": t counts from the firmware's first speed packet


@dataclass
class Run:
    """What a flight left behind."""

    returncode: int
    stderr: str
    samples: dict
    packets: list
    gpio: Gpio
    motor: MotorBoard
    nav: NavBoard
    errors: list
    applied: list = field(default_factory=list)
    firmware_log: Path | None = None
    init_end: float | None = None  # s: the first speed packet
    exe_sha256: str | None = None  # of the program that connected (/proc/PID/exe)
    frames: tuple = ()  # (times s, sequence numbers) of the frames sent
    nav_overruns: int = 0  # frames the port had no room for
    port_termios: dict | None = None  # tcgetattr of each port after the firmware's init
    speed_packet_times: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def pwm(self):
        """(times s, 4 PWMs) of the speed packets the firmware sent."""
        if not self.packets:
            return np.zeros(0), np.zeros((0, 4))
        t = np.array([p[0] for p in self.packets]) * 1e-9 - T0_NS * 1e-9
        return t, np.array([p[1] for p in self.packets], dtype=float)


class VirtualDrone:
    def __init__(
        self,
        vehicle,
        workdir: Path,
        *,
        bench: Bench | None = None,
        seed: int = 1,
        events: Sequence[Event] = (),
        duration: float = 10.0,
        realtime: bool = False,
        strip_nonblock: bool = False,
        seq_start: int | None = None,
        wind_torque=None,
        hang_timeout: float = 30.0,
        after_init: bool = False,
        motors=None,
    ):
        self.vehicle = vehicle
        self.work = Path(workdir)
        self.work.mkdir(parents=True, exist_ok=True)
        self.plant = Plant(vehicle, bench=bench, motors=motors)
        self.gpio = Gpio()
        self.motor = MotorBoard(self.gpio)
        self.nav = NavBoard(seed=seed, seq_at_start=seq_start)
        self.gpio.cutout_line = self.motor.cutout_line
        self.gpio.on_change = self._on_gpio
        self.events = list(events)
        self.duration = duration
        self.after_init = after_init  # the duration counts from the first speed packet
        self.realtime = realtime
        self.strip_nonblock = strip_nonblock
        self.wind_torque = wind_torque  # t -> body torque (N m), or None
        self.hang_timeout = hang_timeout
        self.now = T0_NS
        self.plant_t = T0_NS
        self.next_frame = T0_NS + FRAME_NS
        self.next_sample = T0_NS
        self.deliveries: list[tuple[int, int, int, bytes]] = []  # heap (t, order, fd, data)
        self._order = 0
        self.samples: dict[str, list[float]] = {
            k: []
            for k in (
                "t",
                "x",
                "y",
                "z",
                "roll",
                "pitch",
                "yaw",
                "p",
                "q",
                "r",
                "pwm1",
                "pwm2",
                "pwm3",
                "pwm4",
                "wind_torque",
            )
        }
        self.errors: list[str] = []
        self.stdin_log: list[tuple[int, bytes]] = []
        self.applied: list[tuple[int, Event]] = []
        self.exe_sha256: str | None = None
        self.port_termios: dict | None = None
        self.frame_times: list[int] = []
        self.frame_seqs: list[int] = []
        self.nav_overruns = 0  # frames lost to a full port buffer
        self._open_devices()

    # -- devices -----------------------------------------------------------------------------------
    def _pty(self, name: str):
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        os.set_blocking(master, False)
        link = self.work / name
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(os.ttyname(slave))
        return master, slave, link

    def _open_devices(self):
        self.motor_m, self.motor_s, self.motor_path = self._pty("ttyO0")
        self.nav_m, self.nav_s, self.nav_path = self._pty("ttyO1")
        self.gpio_path = self.work / "gpio"
        self.gpio_path.write_bytes(b"")
        self.lock_path = self.work / "asmc-firmware.lock"
        self.stdin_r, self.stdin_w = os.pipe()
        os.set_blocking(self.stdin_w, False)
        self.sock, self.child_sock = socket.socketpair()

    def device_args(self) -> list[str]:
        return [
            "--motors",
            str(self.motor_path),
            "--navboard",
            str(self.nav_path),
            "--gpio",
            str(self.gpio_path),
            "--lock",
            str(self.lock_path),
        ]

    def close(self):
        for fd in (self.motor_m, self.motor_s, self.nav_m, self.nav_s, self.stdin_r, self.stdin_w):
            with contextlib.suppress(OSError):
                os.close(fd)
        self.sock.close()
        with contextlib.suppress(OSError):
            self.child_sock.close()

    def _on_gpio(self, pin: int, t: int) -> None:
        self.motor.on_gpio(pin, t)
        if pin == facts.PIN_NAV_RESET:
            self.nav.set_reset(self.gpio.driven(pin) == 0)

    # -- time ------------------------------------------------------------------------------------
    def _deliver(self, t: int, fd: int, data: bytes):
        heapq.heappush(self.deliveries, (t, self._order, fd, data))
        self._order += 1

    def _take_firmware_bytes(self):
        """Every byte the firmware has written, to its board, at the time now."""
        for fd, board in ((self.motor_m, self.motor), (self.nav_m, self.nav)):
            while True:
                try:
                    data = os.read(fd, 4096)
                except (BlockingIOError, OSError):
                    break
                if not data:
                    break
                board.receive(self.now, data)
        if self.motor.packets and self.port_termios is None:
            # The ports as the firmware set them up, once its init is over.
            self.port_termios = {
                name: termios.tcgetattr(fd)
                for name, fd in (("motors", self.motor_s), ("navboard", self.nav_s))
            }
        for board, fd in ((self.motor, self.motor_m), (self.nav, self.nav_m)):
            for due, data in board.replies:
                self._deliver(due, fd, data)
            board.replies.clear()

    def _write(self, fd: int, data: bytes) -> bool:
        try:
            os.write(fd, data)
            return True
        except BlockingIOError:
            return False  # the port's buffer is full: an overrun, the bytes are lost

    def _apply_event(self, ev: Event):
        self.applied.append((self.now, ev))
        if ev.kind == "stdin":
            assert isinstance(ev.value, bytes), ev
            self.stdin_log.append((self.now, ev.value))
            os.write(self.stdin_w, ev.value)
        elif ev.kind == "nav-fault":
            assert ev.value is None or isinstance(ev.value, str), ev
            self.nav.fault = ev.value
        elif ev.kind == "block-motor":
            assert isinstance(ev.value, int), ev
            self.motor.block(ev.value)
        elif ev.kind == "kick":
            self.plant.w = self.plant.w + np.asarray(ev.value, dtype=float)
        elif ev.kind == "call":
            assert callable(ev.value), ev
            ev.value(self)
        else:
            raise ValueError(ev.kind)

    def event_time(self, ev: Event) -> int | None:
        if ev.after is None:
            base = T0_NS
        elif ev.after == "init":
            if not self.motor.packets:
                return None
            base = self.motor.packets[0][0]
        else:
            raise ValueError(ev.after)
        return base + int(round(ev.t * 1e9))

    def _next_event_ns(self):
        times = [t for t in map(self.event_time, self.events) if t is not None]
        return min(times) if times else None

    def _due_events(self, t: int) -> list[Event]:
        due = [
            (et, i, ev)
            for i, ev in enumerate(self.events)
            if (et := self.event_time(ev)) is not None and et <= t
        ]
        due.sort(key=lambda x: (x[0], x[1]))
        for _, _, ev in due:
            self.events.remove(ev)
        return [ev for _, _, ev in due]

    def advance(self, target: int, until_delivery: bool) -> None:
        """Run the boards and the plant from now to `target`, or to the first delivery."""
        delivered = False
        while True:
            candidates = [target, self.plant_t + PLANT_DT_NS, self.next_frame]
            if self.deliveries:
                candidates.append(self.deliveries[0][0])
            ev_t = self._next_event_ns()
            if ev_t is not None:
                candidates.append(ev_t)
            t = max(min(candidates), self.now)
            self.now = t
            while self.plant_t + PLANT_DT_NS <= t:
                self._plant_step()
            for ev in self._due_events(t):
                self._apply_event(ev)
                delivered = delivered or ev.kind == "stdin"
            while self.deliveries and self.deliveries[0][0] <= t:
                _, _, fd, data = heapq.heappop(self.deliveries)
                delivered = self._write(fd, data) or delivered
            if self.next_frame <= t:
                delivered = self._frames(t) or delivered
            if t >= target or (until_delivery and delivered):
                return

    def _frames(self, t: int) -> bool:
        nav = self.nav
        period = FRAME_NS // FLOOD_FACTOR if nav.fault == "flood" else FRAME_NS
        sent = False
        while self.next_frame <= t:
            self.next_frame += period
            if nav.in_reset or not nav.streaming or nav.fault == "silence":
                continue
            frame = nav.frame(self.plant)
            self.frame_times.append(t)
            self.frame_seqs.append(nav.seq)
            ok = self._write(self.nav_m, frame)
            self.nav_overruns += not ok
            sent = ok or sent
        return sent

    def _plant_step(self):
        dt = PLANT_DT_NS * 1e-9
        pwm = self.motor.pwm_at(self.plant_t)
        tsec = (self.plant_t - T0_NS) * 1e-9
        wind = np.zeros(3) if self.wind_torque is None else np.asarray(self.wind_torque(tsec))
        self.plant.disturbance_torque = wind
        self.plant.step(dt, np.array(pwm, dtype=float))
        self.plant_t += PLANT_DT_NS
        if self.plant_t >= self.next_sample:
            self.next_sample += SAMPLE_EVERY_NS
            s = self.samples
            s["t"].append((self.plant_t - T0_NS) * 1e-9)
            for k, v in zip("xyz", self.plant.p):
                s[k].append(v)
            for k, v in zip(("roll", "pitch", "yaw"), self.plant.attitude()):
                s[k].append(v)
            for k, v in zip("pqr", self.plant.w):
                s[k].append(v)
            for i, v in enumerate(pwm):
                s[f"pwm{i + 1}"].append(v)
            s["wind_torque"].append(float(np.linalg.norm(wind)))

    # -- the link to the shim --------------------------------------------------------------------
    def _answer(self, data: bytes) -> bytes:
        op, a, b, _, t = REQUEST.unpack(data)
        if not self.realtime:
            self._take_firmware_bytes()
        status, value = 0, 0
        if op == OP_HELLO:
            self.exe_sha256 = _exe_sha256(a)
            value = (0 if self.realtime else FLAG_VIRTUAL_CLOCK) | (
                FLAG_STRIP_NONBLOCK if self.strip_nonblock else 0
            )
        elif op == OP_GPIO_DIR:
            status = self.gpio.direction(self.now, a, b)
        elif op == OP_GPIO_WRITE:
            status = self.gpio.write(self.now, a, b)
        elif op == OP_GPIO_READ:
            status, value = self.gpio.read(self.now, a)
        elif op == OP_ADVANCE and not self.realtime:
            self.advance(max(t, self.now), bool(a))
        else:
            status = -22
        return REPLY.pack(status, value, self.now)

    def _recv_request(self, timeout: float) -> bytes | None:
        self.sock.settimeout(timeout)
        buf = b""
        while len(buf) < REQUEST.size:
            try:
                chunk = self.sock.recv(REQUEST.size - len(buf))
            except TimeoutError:
                if buf:
                    continue
                return None
            if not chunk:
                return b""
            buf += chunk
        return buf

    # -- running the firmware ----------------------------------------------------------------------
    def fly(
        self,
        command: list[str],
        env_extra: dict | None = None,
        preload: Path | None = None,
        stop_at_end: bool = True,
    ) -> Run:
        env = dict(os.environ)
        env["VDRONE_FD"] = str(self.child_sock.fileno())
        if preload is not None:
            env["LD_PRELOAD"] = str(preload)
        if self.strip_nonblock:
            env["VDRONE_STRIP_PATH"] = str(self.nav_path)
        env.update(env_extra or {})
        err_path = self.work / "firmware.stderr"
        with open(err_path, "wb") as err:
            proc = subprocess.Popen(
                command,
                stdin=self.stdin_r,
                stdout=subprocess.DEVNULL,
                stderr=err,
                env=env,
                pass_fds=(self.child_sock.fileno(),),
                cwd=self.work,
            )
        self.child_sock.close()
        try:
            if self.realtime:
                self._serve_realtime(proc, stop_at_end)
            else:
                self._serve_virtual(proc, stop_at_end)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        self._take_firmware_bytes()
        stderr = err_path.read_text(errors="replace")
        errors = (
            [f"motor board: {e}" for e in self.motor.errors]
            + [f"navboard: {e}" for e in self.nav.errors]
            + [f"gpio: {e}" for e in self.gpio.errors]
            + self.errors
        )
        return Run(
            proc.returncode,
            stderr,
            {k: np.array(v) for k, v in self.samples.items()},
            list(self.motor.packets),
            self.gpio,
            self.motor,
            self.nav,
            errors,
            [((t - T0_NS) * 1e-9, ev) for t, ev in self.applied],
            init_end=(self.motor.packets[0][0] - T0_NS) * 1e-9 if self.motor.packets else None,
            exe_sha256=self.exe_sha256,
            nav_overruns=self.nav_overruns,
            port_termios=self.port_termios,
            frames=((np.array(self.frame_times) - T0_NS) * 1e-9, np.array(self.frame_seqs)),
        )

    def _serve_virtual(self, proc, stop_at_end: bool):
        stopping = False
        while True:
            end = T0_NS + int(self.duration * 1e9)
            if self.after_init:
                # At most 10 s for the init; then the duration from the first speed packet.
                end = (self.motor.packets[0][0] if self.motor.packets else T0_NS + 10**10) + int(
                    self.duration * 1e9
                )
            data = self._recv_request(self.hang_timeout)
            if data is None:
                self.errors.append(
                    f"firmware hung: no system call for {self.hang_timeout:g} s "
                    f"of real time at t={(self.now - T0_NS) * 1e-9:.3f} s"
                )
                proc.kill()
                return
            if data == b"":
                proc.wait()
                return
            reply = self._answer(data)
            if self.now >= end and not stopping:
                if proc.poll() is None and stop_at_end:
                    proc.send_signal(signal.SIGTERM)
                stopping = True
            try:
                self.sock.sendall(reply)
            except (BrokenPipeError, ConnectionResetError):  # the firmware has exited
                proc.wait()
                return
            if stopping and self.now >= end + 2_000_000_000 and proc.poll() is None:
                self.errors.append("firmware did not exit 2 s after SIGTERM")
                proc.kill()
                return

    def _serve_realtime(self, proc, stop_at_end: bool):
        import select

        start = time.monotonic_ns()
        end = start + int(self.duration * 1e9)
        self.sock.setblocking(False)
        buf = b""
        stopping = False
        while True:
            real = time.monotonic_ns()
            if real >= end and not stopping:
                if proc.poll() is None and stop_at_end:
                    proc.send_signal(signal.SIGTERM)
                stopping = True
            if stopping and (proc.poll() is not None or real >= end + 3_000_000_000):
                return
            self.now = T0_NS + (real - start)
            self._take_firmware_bytes()
            self.advance(self.now, False)
            ready, _, _ = select.select([self.sock, self.motor_m, self.nav_m], [], [], 0.0005)
            if self.sock in ready:
                try:
                    chunk = self.sock.recv(4096)
                except BlockingIOError:
                    chunk = None
                if chunk == b"":
                    proc.wait()
                    return
                buf += chunk or b""
                while len(buf) >= REQUEST.size:
                    data, buf = buf[: REQUEST.size], buf[REQUEST.size :]
                    self._take_firmware_bytes()
                    self.sock.setblocking(True)
                    self.sock.sendall(self._answer(data))
                    self.sock.setblocking(False)

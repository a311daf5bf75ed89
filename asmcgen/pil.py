"""Processor-in-the-loop: the firmware built for the drone, running under qemu-arm with its
simulation HAL, flies the Python plant over pipes, tick by tick. The same firmware built for the
host receives the very same frames, so the two builds' commands can be compared at every tick.

Frames (firmware_stub/README.md): in, "ASMI" tick flags 0, then the 8 measurement and 12
reference values as little-endian doubles; out, "ASMO" tick status overruns, U1..U4 as doubles,
then the four PWM values as uint16, in the board's motor numbering (firmware_stub/README.md,
"Frames and motors").
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import tools
from .errors import ToolError
from .firmware import FirmwareBuild
from .sim import Plant, Scenario

IN_FRAME = struct.Struct("<4sIII8d12d")
OUT_FRAME = struct.Struct("<4sIII4d4H")
FLAG_ARM = 1

# Both builds get the same inputs every tick; they differ only where the two compilers and libms
# round differently (cosf, the order gcc picks for independent operations). Per channel, |dU|
# relative to that channel's max |U| over the run: 1e-4 is about a thousand float ulps, far above
# that and far below any wrong coefficient or wiring.
AGREEMENT_TOL = 1e-4


class FirmwareProcess:
    """A running firmware with the simulation HAL, stepped one frame at a time."""

    def __init__(self, build: FirmwareBuild):
        self.build = build
        self.what = f"{build.binary.name} for {build.target.name}"
        self.proc = tools.start(build.command("--hal", "sim"), self.what)

    def send(self, tick: int, y: np.ndarray, ref: np.ndarray, arm: bool = True) -> None:
        try:
            stdin = self.proc.stdin
            assert stdin is not None  # tools.start pipes it
            stdin.write(IN_FRAME.pack(b"ASMI", tick, FLAG_ARM if arm else 0, 0, *y, *ref))
            stdin.flush()
        except BrokenPipeError:
            raise tools.stopped(self.proc, self.what) from None

    def receive(self) -> tuple[int, int, int, np.ndarray, np.ndarray]:
        """(tick, status, overruns, U[4], pwm[4]) of the frame just sent."""
        data = tools.read_exactly(self.proc, OUT_FRAME.size, self.what)
        if len(data) != OUT_FRAME.size:
            raise tools.stopped(self.proc, self.what)
        magic, tick, status, overruns, *rest = OUT_FRAME.unpack(data)
        if magic != b"ASMO":
            raise ToolError(f"{self.build.binary}: bad output frame {data[:4]!r}")
        return tick, status, overruns, np.array(rest[:4]), np.array(rest[4:], dtype=np.uint16)

    def close(self) -> int:
        return tools.finish(self.proc)


@dataclass(frozen=True)
class PilResult:
    ticks: int
    t: np.ndarray  # s
    y: np.ndarray  # true measurement per tick
    u_target: np.ndarray  # commands of the target build
    u_host: np.ndarray  # of the host build, on the same inputs
    pwm: np.ndarray  # motor commands of the target build, board motors 1..4
    status: np.ndarray  # firmware status words of the target build
    tracking_error: np.ndarray  # max |e| of z, phi, theta, psi in the scenario's window
    bounds: tuple[float, ...]

    def agreement(self) -> np.ndarray:
        """Per channel, max |U_target - U_host| / max |U_target|."""
        scale = np.maximum(np.abs(self.u_target).max(axis=0), 1e-30)
        return np.abs(self.u_target - self.u_host).max(axis=0) / scale

    @property
    def bit_identical_ticks(self) -> int:
        return int(np.sum(np.all(self.u_target == self.u_host, axis=1)))

    @property
    def passed(self) -> bool:
        return bool(
            np.all(self.agreement() <= AGREEMENT_TOL)
            and np.all(self.tracking_error <= np.asarray(self.bounds))
        )


def run(
    target: FirmwareBuild,
    host: FirmwareBuild,
    plant: Plant,
    scenario: Scenario,
    sample_time: float,
    progress: Callable[[float], None] | None = None,
) -> PilResult:
    """Fly `scenario` with the target build's commands; the host build shadows it."""
    steps = int(round(scenario.duration / sample_time))
    procs = [FirmwareProcess(target), FirmwareProcess(host)]
    t = np.arange(steps + 1) * sample_time
    rows = []  # per tick: (y, U target, U host, pwm, status)
    x = plant.x0()
    try:
        for k in range(steps + 1):
            y = np.asarray(plant.measure(x), dtype=float).ravel()
            ref = scenario.reference(t[k])
            for p in procs:
                p.send(k, y, ref)
            (tick, status, _, u, pwm), (_, _, _, u_host, _) = (p.receive() for p in procs)
            if tick != k:
                raise RuntimeError(f"firmware answered tick {tick} to tick {k}")
            rows.append((y, u, u_host, pwm, status))
            if k < steps:
                x = np.asarray(plant.step(x, u, t[k]), dtype=float).ravel()
            if progress is not None and k % 200 == 0:
                progress(k / steps)
    finally:
        for p in procs:
            p.close()
    ys, uts, uhs, pwms, sts = zip(*rows)
    y = np.array(ys)
    w = (t >= scenario.window[0] - 1e-12) & (t <= scenario.window[1] + 1e-12)
    refs = np.array([scenario.reference(tk)[:4] for tk in t])
    err = np.abs(refs - y[:, :4])[w].max(axis=0)
    return PilResult(
        steps + 1,
        t,
        y,
        np.array(uts),
        np.array(uhs),
        np.array(pwms),
        np.array(sts, dtype=np.uint32),
        err,
        scenario.bounds,
    )

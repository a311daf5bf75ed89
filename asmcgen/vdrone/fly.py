"""Flying a firmware build on the virtual drone: the binary to run (the shipped build on the
host, under the interposer; the ARM build's test link under qemu-arm), and one flight."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from .. import tools
from ..errors import UserError
from . import shim
from .emulator import Event, Run, VirtualDrone
from .plant import Bench


@dataclass(frozen=True)
class Flyable:
    """A firmware as the virtual drone runs it."""

    target: str
    command: tuple[str, ...]  # runner + binary
    binary: Path  # the file executed
    shipped: Path  # the binary `asmcgen build` ships
    preload: Path | None
    supports_log: bool

    def sha256(self) -> str:
        return hashlib.sha256(self.binary.read_bytes()).hexdigest()


def prepare(build, workdir: Path, relink=None) -> Flyable:
    """`build` is an `asmcgen.firmware.FirmwareBuild`. On the host the shipped binary itself
    flies (LD_PRELOAD reaches it); on the drone's target its objects are linked a second time
    with -Wl,--wrap to the shim: a test link, for the virtual drone only."""
    from .. import firmware

    if not build.target.emulator:
        binary, preload = build.binary, shim.host_preload()
    else:
        relink = relink or getattr(firmware, "relink_wrapped", None)
        if relink is None:
            raise UserError(
                "this firmware has no relink_wrapped(): the ARM build cannot be "
                "linked to the virtual drone's GPIO shim"
            )
        binary = Path(
            relink(
                build,
                [shim.wrap_object(build.target)],
                Path(workdir) / "asmc-firmware-vdrone",
                wrapped=shim.WRAPPED,
            )
        )
        preload = None
    command = (*build.target.emulator, str(binary))
    help_text = tools.run(
        [*command, "--help"], check=False, timeout=30, what="asking the firmware for its options"
    )
    return Flyable(
        build.target.name,
        command,
        binary,
        build.binary,
        preload,
        "--log" in help_text.stdout + help_text.stderr,
    )


def fly(
    flyable: Flyable,
    cfg,
    workdir: Path,
    *,
    duration: float,
    events=(),
    bench: Bench | None = None,
    args=(),
    seed: int = 1,
    wind_torque=None,
    strip_nonblock: bool = False,
    seq_start: int | None = None,
    realtime: bool = False,
    initial_attitude=None,
    log: bool = True,
    after_init: bool = True,
) -> Run:
    """One flight of `duration` virtual seconds (real ones when `realtime`) of the vehicle of
    configuration `cfg` (its [motors] thrust curve, when it has one)."""
    drone = VirtualDrone(
        cfg.vehicle,
        Path(workdir),
        bench=bench,
        seed=seed,
        events=list(events),
        duration=duration,
        realtime=realtime,
        strip_nonblock=strip_nonblock,
        seq_start=seq_start,
        wind_torque=wind_torque,
        after_init=after_init,
        motors=getattr(cfg, "motors", None),
    )
    if initial_attitude is not None:
        from .plant import from_euler

        drone.plant.q = from_euler(*initial_attitude)
    extra = list(args)
    log_path = Path(workdir) / "firmware-log.txt"
    if log and flyable.supports_log:
        extra += ["--log", str(log_path)]
    try:
        run = drone.fly([*flyable.command, *drone.device_args(), *extra], preload=flyable.preload)
    finally:
        drone.close()
    run.firmware_log = log_path if log_path.is_file() else None
    return run


__all__ = ["Event", "Flyable", "prepare", "fly"]

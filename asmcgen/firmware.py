"""Firmware builds: a configuration's generated controller inside `firmware_stub/`, compiled for
the host or for the drone, and what the build costs on the target (sizes, stack, instructions).
"""

from __future__ import annotations

import re
import shutil
import tempfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from . import tools
from .atomic import replace_folder
from .cflags import make_variables
from .codegen.render import write_atomically
from .config import Config
from .errors import UserError
from .pipeline import generate
from .targets import TARGETS, Target

BINARY = "asmc-firmware"


def firmware_dir() -> Path:
    """`firmware_stub/` inside an installed wheel, else the top-level one of a source checkout."""
    packaged = Path(str(resources.files("asmcgen"))) / "firmware_stub"
    if (packaged / "Makefile").is_file():
        return packaged
    return Path(__file__).resolve().parents[1] / "firmware_stub"


def platform_source(target: Target) -> Path:
    """The target's platform file: one of `firmware_stub/`, or the absolute path it names."""
    return firmware_dir() / target.platform


def require(target: Target, run: bool = False) -> None:
    """Refuse, naming the packages to install, when the target's compiler (or emulator) is
    absent, or its platform file."""
    missing = [t for t in (target.cc, *(target.emulator[:1] if run else ())) if not shutil.which(t)]
    if missing:
        raise UserError(
            f"target {target.name}: {', '.join(missing)} not found; install it with "
            f"`apt-get install {' '.join(target.packages)}` (the README's set-up does)"
        )
    platform = platform_source(target)
    if not platform.is_file():
        raise UserError(f"target {target.name}: {platform}: no such platform file")
    if run and target.emulator:
        # An emulator that is there but broken or hanging is refused now, not after the build.
        tools.run(
            [target.emulator[0], "--version"],
            timeout=tools.timeout_limit(10.0),
            what="checking that it runs",
        )


@dataclass(frozen=True)
class FirmwareBuild:
    target: Target
    name: str  # of the controller
    build_dir: Path

    @property
    def binary(self) -> Path:
        return self.build_dir / BINARY

    def command(self, *args: str) -> list[str]:
        """How to run the firmware on this machine (under qemu-arm for the drone)."""
        return [*self.target.emulator, str(self.binary), *args]

    @property
    def obj_dir(self) -> Path:
        return self.build_dir / "obj"

    def objects(self) -> list[Path]:
        """The object files built for the binary, those of the HAL library included."""
        return sorted(self.obj_dir.glob("*.o"))

    @property
    def hal_library(self) -> Path:
        """The HALs (`hal_*.o`) as one library: the link takes those the platform names."""
        return self.obj_dir / "libhal.a"

    def text_size(self, path: Path) -> int:
        """Bytes of .text of an object or binary (Berkeley `size`)."""
        out = tools.run(
            # absolute, so that a path starting with '-' is not read as an option
            [self.target.tool("size"), str(Path(path).absolute())],
            what="section sizes",
        ).stdout.splitlines()
        return int(out[1].split()[0])

    def controller_text(self) -> int:
        return self.text_size(self.obj_dir / f"{self.name}.o")

    def firmware_text(self) -> int:
        return self.text_size(self.binary)

    def step_stack(self) -> int:
        """Bytes of stack of NAME_step, from gcc's -fstack-usage."""
        su = (self.obj_dir / f"{self.name}.su").read_text()
        m = re.search(rf":{self.name}_step\t(\d+)\t", su)
        if m is None:
            raise RuntimeError(f"no {self.name}_step in {self.obj_dir / self.name}.su")
        return int(m.group(1))

    def instructions_per_step(self, steps: int = 200) -> float:
        """Instructions executed per controller step, libm included: the bench loop with the step
        minus the same loop without it, counted one instruction per block with
        `qemu-arm -singlestep -d nochain,exec`."""
        if not self.target.emulator:
            raise ValueError("instruction counts need an emulated target")
        counts = []
        with tempfile.TemporaryDirectory(prefix="asmcgen-count-") as tmp:
            log = Path(tmp) / "exec.log"
            for extra in ((), ("--no-step",)):
                cmd = [
                    *self.target.emulator,
                    "-singlestep",
                    "-d",
                    "nochain,exec",
                    "-D",
                    str(log),
                    str(self.binary),
                    "--bench",
                    str(steps),
                    *extra,
                ]
                tools.run(cmd, text=False, what="counting instructions")
                with open(log, "rb") as fh:
                    counts.append(sum(1 for line in fh if line.startswith(b"Trace")))
        return (counts[0] - counts[1]) / steps


def motor_defines(cfg: Config) -> list[str]:
    """The configuration's [motors] table as the firmware's -D flags: its one thrust curve."""
    if cfg.motors is None:
        raise UserError(
            f"{cfg.source}: [motors]: missing section; the firmware needs the rotors' "
            f"thrust curve and PWM cap (see asmcgen/configs/ardrone2.toml)"
        )
    m = cfg.motors
    lo, hi = rotor_range(cfg)
    return [
        f"-DFW_THRUST_K2={m.thrust_k2!r}",
        f"-DFW_THRUST_K1={m.thrust_k1!r}",
        f"-DFW_PWM_MAX={int(m.pwm_max)}",
        f"-DFW_THRUST_MIN={lo!r}",
        f"-DFW_THRUST_MAX={hi!r}",
    ]


def rotor_range(cfg: Config) -> tuple[float, float]:
    """N, the range the firmware's mixer keeps each rotor in: vehicle.thrust_min/thrust_max
    when given (the configuration refuses a thrust_max that is not the [motors] curve at
    pwm_max), else the curve at PWM 0 and at pwm_max."""
    assert cfg.motors is not None
    if cfg.vehicle.has_rotor_range:
        return cfg.vehicle.thrust_min, cfg.vehicle.thrust_max
    return cfg.motors.thrust(0.0), cfg.motors.f_max


def build(cfg: Config, target_name: str, out_dir: Path) -> FirmwareBuild:
    """Generate `cfg`, then make the firmware for `target_name` into `out_dir`: the binary
    `out_dir/asmc-firmware`, its objects in `out_dir/obj/`."""
    target = TARGETS[target_name]
    require(target)
    out_dir = Path(out_dir)
    defines = motor_defines(cfg)
    # Recorded beside the objects. Every build makes all of them afresh (below), so none built
    # with other -D flags can be reused.
    flags = " ".join([target.cc, *target.cflags, *defines]) + "\n"
    _, files = generate(cfg, target=target)
    # make cannot name paths with spaces or its special characters, so the firmware is made in
    # a private folder of the system's temporary directory, then put in place as one folder.
    with tempfile.TemporaryDirectory(prefix="asmcgen-fw-") as tmp:
        work = Path(tmp) / "build"
        if not _MAKE_SAFE.match(str(work)):
            raise UserError(
                f"{work}: the temporary folder's path has characters make cannot "
                f"handle; set TMPDIR to a plain path"
            )
        platform = platform_source(target)
        if not _MAKE_SAFE.match(str(platform)):
            raise UserError(
                f"target {target.name}: {platform}: make cannot handle the characters of this "
                f"platform file's path; use a plain path"
            )
        src = work / "controller" / cfg.name
        write_atomically(files, src)
        cmd = [
            "make",
            "-s",
            "-C",
            str(firmware_dir()),
            f"CC={target.cc}",
            f"AR={target.tool('ar')}",
            f"PLATFORM={platform}",
            *(f"{k}={v}" for k, v in make_variables().items()),
            f"NAME={cfg.name}",
            f"CONTROLLER_DIR={src}",
            f"BUILD={work}",
            f"TARGET_CFLAGS={' '.join(target.cflags)}",
            f"TARGET_LDFLAGS={' '.join(target.ldflags)}",
            f"FW_DEFS={' '.join(defines)}",
        ]
        tools.run(cmd, what=f"firmware build for {target.name}")
        (work / "obj" / "defines.txt").write_text(flags)

        def fill(folder: Path) -> None:
            shutil.copytree(work, folder, dirs_exist_ok=True)

        replace_folder(out_dir, fill)
    return FirmwareBuild(target, cfg.name, out_dir)


_MAKE_SAFE = re.compile(r"[A-Za-z0-9_./+-]+\Z")


DEFAULT_WRAPPED = ("ioctl", "clock_gettime", "clock_nanosleep", "poll")


def relink_wrapped(
    build: FirmwareBuild,
    shim_objects: list[Path],
    out: Path,
    wrapped: tuple[str, ...] = DEFAULT_WRAPPED,
) -> Path:
    """Link the objects of `build` a second time with `-Wl,--wrap=SYM` for each of `wrapped`,
    against `shim_objects` (which define `__wrap_SYM` and may call `__real_SYM`), with the
    build's own compiler and flags. A test link for the virtual drone only: the binary that
    flies is `build.binary`."""
    # linked as the Makefile links them: the HALs from their library
    objects = [o for o in build.objects() if not o.name.startswith("hal_")]
    if not objects:
        raise RuntimeError(f"{build.obj_dir}: no object files to relink")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [
        build.target.cc,
        *build.target.cflags,
        *build.target.ldflags,
        "-o",
        str(out),
        *map(str, objects),
        str(build.hal_library),
        *map(str, shim_objects),
        *(f"-Wl,--wrap={s}" for s in wrapped),
        "-lm",
    ]
    tools.run(cmd, what=f"relink of {build.binary}")
    return out

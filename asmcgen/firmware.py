"""Firmware builds: a configuration's generated controller inside `firmware_stub/`, compiled for
the host or for the drone, and what the build costs on the target (sizes, stack, instructions).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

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


def require(target: Target, run: bool = False) -> None:
    """Refuse, naming the packages to install, when the target's compiler (or runner) is absent."""
    missing = [t for t in (target.cc, *(target.runner[:1] if run else ())) if not shutil.which(t)]
    if missing:
        pkgs = " ".join(target.packages + (("qemu-user",) if run and target.runner else ()))
        raise UserError(f"target {target.name}: {', '.join(missing)} not found; install it with "
                        f"`apt-get install {pkgs}` (the README's set-up does)")


@dataclass(frozen=True)
class FirmwareBuild:
    target: Target
    name: str            # of the controller
    build_dir: Path

    @property
    def binary(self) -> Path:
        return self.build_dir / BINARY

    def command(self, *args: str) -> list[str]:
        """How to run the firmware on this machine (under qemu-arm for the drone)."""
        return [*self.target.runner, str(self.binary), *args]

    @property
    def obj_dir(self) -> Path:
        return self.build_dir / "obj"

    def objects(self) -> list[Path]:
        """The object files the binary was linked from (for `relink_wrapped`)."""
        return sorted(self.obj_dir.glob("*.o"))

    def text_size(self, path: Path) -> int:
        """Bytes of .text of an object or binary (Berkeley `size`)."""
        out = subprocess.run([self.target.tool("size"), str(path)], capture_output=True,
                             text=True, check=True).stdout.splitlines()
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
        if not self.target.runner:
            raise ValueError("instruction counts need an emulated target")
        counts = []
        with tempfile.TemporaryDirectory(prefix="asmcgen-count-") as tmp:
            log = Path(tmp) / "exec.log"
            for extra in ((), ("--no-step",)):
                cmd = [*self.target.runner, "-singlestep", "-d", "nochain,exec", "-D", str(log),
                       str(self.binary), "--bench", str(steps), *extra]
                subprocess.run(cmd, capture_output=True, check=True)
                with open(log, "rb") as fh:
                    counts.append(sum(1 for line in fh if line.startswith(b"Trace")))
        return (counts[0] - counts[1]) / steps


def motor_defines(cfg: Config) -> list[str]:
    """The configuration's [motors] table as the firmware's -D flags: its one thrust curve."""
    if cfg.motors is None:
        raise UserError(f"{cfg.source}: [motors]: missing section; the firmware needs the rotors' "
                        f"thrust curve and PWM cap (see asmcgen/configs/ardrone2.toml)")
    m = cfg.motors
    return [f"-DFW_THRUST_K2={m.thrust_k2!r}", f"-DFW_THRUST_K1={m.thrust_k1!r}",
            f"-DFW_PWM_MAX={int(m.pwm_max)}"]


def build(cfg: Config, target_name: str, out_dir: Path) -> FirmwareBuild:
    """Generate `cfg`, then make the firmware for `target_name` into `out_dir`: the binary
    `out_dir/asmc-firmware`, its objects in `out_dir/obj/`."""
    target = TARGETS[target_name]
    require(target)
    out_dir = Path(out_dir)
    defines = motor_defines(cfg)
    stamp = out_dir / "obj" / "defines.txt"   # objects built with other -D flags are stale
    flags = " ".join([target.cc, *target.cflags, *defines]) + "\n"
    if stamp.is_file() and stamp.read_text() != flags:
        shutil.rmtree(stamp.parent)
    _, files = generate(cfg)
    src = out_dir / "controller" / cfg.name
    write_atomically(files, src)
    cmd = ["make", "-s", "-C", str(firmware_dir()), f"CC={target.cc}", f"NAME={cfg.name}",
           f"CONTROLLER_DIR={src.resolve()}", f"BUILD={out_dir.resolve()}",
           f"TARGET_CFLAGS={' '.join(target.cflags)}", f"TARGET_LDFLAGS={' '.join(target.ldflags)}",
           f"FW_DEFS={' '.join(defines)}"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"firmware build for {target.name} failed:\n{' '.join(cmd)}\n"
                           f"{proc.stdout}{proc.stderr}")
    stamp.write_text(flags)
    return FirmwareBuild(target, cfg.name, out_dir)


DEFAULT_WRAPPED = ("ioctl", "clock_gettime", "clock_nanosleep", "poll")


def relink_wrapped(build: FirmwareBuild, shim_objects: list[Path], out: Path,
                   wrapped: tuple[str, ...] = DEFAULT_WRAPPED) -> Path:
    """Link the objects of `build` a second time with `-Wl,--wrap=SYM` for each of `wrapped`,
    against `shim_objects` (which define `__wrap_SYM` and may call `__real_SYM`), with the
    build's own compiler and flags. A test link for the virtual drone only: the binary that
    flies is `build.binary`."""
    objects = build.objects()
    if not objects:
        raise RuntimeError(f"{build.obj_dir}: no object files to relink")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [build.target.cc, *build.target.cflags, *build.target.ldflags, "-o", str(out),
           *map(str, objects), *map(str, shim_objects), *(f"-Wl,--wrap={s}" for s in wrapped),
           "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"relink of {build.binary} failed:\n{' '.join(cmd)}\n"
                           f"{proc.stdout}{proc.stderr}")
    return out

"""`asmcgen fuzz`: every law's generated step, and the firmware's input handling, under
AddressSanitizer and UndefinedBehaviorSanitizer on random and adversarial inputs (NaN, +-inf,
subnormals, huge values, angles near +-pi/2). A sanitizer report, or a step that leaves a
non-finite state or command although its non-finite guard is on, is a failure.
"""

from __future__ import annotations

import os
import subprocess
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

from .. import laws
from ..build import host_command
from ..codegen.render import write_atomically
from ..config import Config, shipped_config_path
from ..firmware import firmware_dir
from ..pipeline import generate

SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g")
ENV = {"ASAN_OPTIONS": "detect_leaks=0:abort_on_error=1",
       "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}
FIRMWARE_SOURCES = ("fuzz_parsers.c", "navdata.c", "motorboard.c", "mixer.c", "estimator.c")


@dataclass(frozen=True)
class Outcome:
    what: str
    iterations: int
    passed: bool
    detail: str


def _run(cmd: list[str], what: str, iterations: int) -> Outcome:
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, **ENV})
    detail = (proc.stdout + proc.stderr).strip()
    return Outcome(what, iterations, proc.returncode == 0, detail.splitlines()[-1] if
                   proc.returncode == 0 else detail[-2000:])


def _compile(sources: list[str], includes: list[Path], defines: list[str], exe: Path) -> None:
    cmd = host_command(sources, str(exe), warnings=False, optimize="-O1",
                       flags=(*SANITIZE, *defines, *(f"-I{i}" for i in includes)))
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"building {exe.name} failed:\n{proc.stderr}")


def fuzz_law(cfg: Config, iterations: int, seed: int, work: Path, guard: bool = True) -> Outcome:
    """The step of `cfg` with its non-finite guard forced on (or, to show that the fuzzer can
    fail, off)."""
    cfg = replace(cfg, guards=replace(cfg.guards, nonfinite=guard), strict=False)
    _, files = generate(cfg, warn=lambda message: None)
    src = work / cfg.name
    write_atomically(files, src)
    exe = work / f"fuzz_{cfg.name}"
    here = Path(str(resources.files("asmcgen"))) / "fuzzing"
    _compile([str(here / "fuzz_step.c"), str(src / f"{cfg.name}.c")], [src],
             [f"-DCONTROLLER={cfg.name}_", f'-DCONTROLLER_HEADER="{cfg.name}.h"'], exe)
    return _run([str(exe), str(iterations), str(seed)],
                f"{cfg.name} step ({cfg.law}, {cfg.precision})", iterations)


def fuzz_firmware(iterations: int, seed: int, work: Path) -> Outcome:
    exe = work / "fuzz_parsers"
    fw = firmware_dir()
    _compile([str(fw / s) for s in FIRMWARE_SOURCES], [fw], [], exe)
    return _run([str(exe), str(iterations), str(seed)],
                "firmware: navdata parser, speed packets, mixer, estimator", iterations)


def configurations() -> list[Config]:
    """Every law in both precisions, and the shipped drone configuration."""
    base = laws.load_config()
    out = []
    for law in laws.LAWS:
        for precision in ("double", "float"):
            cfg = laws.with_law(base, law, f"{law}_{precision[0]}")
            out.append(replace(cfg, precision=precision))
    out.append(laws.load_config(shipped_config_path("ardrone2")))
    return out


def run(iterations: int, seed: int, work: Path, progress=lambda what: None,
        cfg: Config | None = None) -> list[Outcome]:
    """Every law in both precisions, the drone's configuration and the firmware's parsers; or
    (`cfg`) the step of that one configuration."""
    out = []
    for c in configurations() if cfg is None else [cfg]:
        progress(c.name)
        out.append(fuzz_law(c, iterations, seed, work))
    if cfg is None:
        progress("firmware")
        out.append(fuzz_firmware(iterations, seed, work))
    return out

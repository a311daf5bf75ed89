"""`asmcgen fuzz`: every law's generated step, and the firmware's input handling, under
AddressSanitizer and UndefinedBehaviorSanitizer on random and adversarial inputs (NaN, +-inf,
subnormals, huge values, angles near +-pi/2). A sanitizer report, or a step that leaves a
non-finite state or command although its non-finite guard is on, is a failure.

Two reproductions of overflows that clamps once hid (`REPRODUCTIONS`) are replayed on every run:
in float, a command that overflows to infinity and is then clamped into its limits, and an
estimate that overflows and is then projected into its bounds, must both be caught by the
non-finite guard (state untouched, command held), not committed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

import numpy as np

from .. import laws, tools
from ..build import CController, host_command
from ..codegen.render import write_atomically
from ..config import Config, shipped_config_path
from ..firmware import firmware_dir
from ..laws.base import STATUS_BITS
from ..pipeline import generate

SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g")
ENV = {
    "ASAN_OPTIONS": "detect_leaks=0:abort_on_error=1",
    "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1",
}
FIRMWARE_SOURCES = ("fuzz_parsers.c", "navdata.c", "motorboard.c", "mixer.c", "estimator.c")


@dataclass(frozen=True)
class Outcome:
    what: str
    iterations: int
    passed: bool
    detail: str


def _run(cmd: list[str], what: str, iterations: int) -> Outcome:
    proc = tools.run(cmd, check=False, env={**os.environ, **ENV}, what=what)
    detail = (proc.stdout + proc.stderr).strip()
    return Outcome(
        what,
        iterations,
        proc.returncode == 0,
        detail.splitlines()[-1] if proc.returncode == 0 else detail[-2000:],
    )


def _compile(sources: list[str], includes: list[Path], defines: list[str], exe: Path) -> None:
    cmd = host_command(
        sources,
        str(exe),
        warnings=False,
        optimize="-O1",
        flags=(*SANITIZE, *defines, *(f"-I{i}" for i in includes)),
    )
    tools.run(cmd, what=f"building {exe.name} with the sanitizers")


def fuzz_law(cfg: Config, iterations: int, seed: int, work: Path, guard: bool = True) -> Outcome:
    """The step of `cfg` with its non-finite guard forced on (or, to show that the fuzzer can
    fail, off)."""
    cfg = replace(cfg, guards=replace(cfg.guards, nonfinite=guard), strict=False)
    _, files = generate(cfg, warn=lambda message: None)
    src = work / cfg.name
    write_atomically(files, src, replace_foreign=True)
    exe = work / f"fuzz_{cfg.name}"
    here = Path(str(resources.files("asmcgen"))) / "fuzzing"
    _compile(
        [str(here / "fuzz_step.c"), str(src / f"{cfg.name}.c")],
        [src],
        [f"-DCONTROLLER={cfg.name}_", f'-DCONTROLLER_HEADER="{cfg.name}.h"'],
        exe,
    )
    return _run(
        [str(exe), str(iterations), str(seed)],
        f"{cfg.name} step ({cfg.law}, {cfg.precision})",
        iterations,
    )


def fuzz_firmware(iterations: int, seed: int, work: Path) -> Outcome:
    exe = work / "fuzz_parsers"
    fw = firmware_dir()
    _compile([str(fw / s) for s in FIRMWARE_SOURCES], [fw], [], exe)
    return _run(
        [str(exe), str(iterations), str(seed)],
        "firmware: navdata parser, speed packets, mixer, estimator",
        iterations,
    )


def configurations() -> list[Config]:
    """Every law in both precisions, the shipped drone configuration, and the float
    configurations with command limits and projection bounds of the reproductions."""
    base = laws.load_config()
    out = []
    for law in laws.LAWS:
        for precision in ("double", "float"):
            cfg = laws.with_law(base, law, f"{law}_{precision[0]}")
            out.append(replace(cfg, precision=precision))
    out.append(laws.load_config(shipped_config_path("ardrone2")))
    out += [r.config() for r in REPRODUCTIONS]
    return out


@dataclass(frozen=True)
class Reproduction:
    """A float configuration and one input whose raw result overflows, then a clamp hides it."""

    name: str
    what: str
    guards: dict
    asmc: dict
    reference: dict  # field index -> value; every other input is 0

    def config(self) -> Config:
        base = laws.with_law(laws.load_config(), "asmc", self.name)
        params = replace(base.params, **self.asmc)
        return replace(
            base,
            precision="float",
            guards=replace(base.guards, **self.guards),
            law_sections={**base.law_sections, "asmc": params},
            strict=False,
        )


REPRODUCTIONS = (
    # k1*s1 = 1000 * 1e36 overflows float; the input sum (1e36) is finite; U1_max then clamps it.
    Reproduction(
        "repro_limits",
        "command limits, ref.z = 1e36",
        {"u_min": (0.0, -5.0, -5.0, -5.0), "u_max": (40.0, 5.0, 5.0, 5.0)},
        {},
        {0: 1e36},
    ),
    # s1 = 1e21, so beta1's rate gamma1*s1*w1 ~ 1e43 overflows; the projection then bounds it.
    Reproduction(
        "repro_bounds",
        "projection bounds, ref.dz = 1e21",
        {},
        {"beta_min": (-10.0,) * 8, "beta_max": (10.0,) * 8},
        {4: 1e21},
    ),
)


def replay_reproductions(work: Path) -> Outcome:
    """Each reproduction's step must return NONFINITE, hold the command and leave the state."""
    failures = []
    for r in REPRODUCTIONS:
        cfg = r.config()
        program, files = generate(cfg, warn=lambda message: None)
        src = work / cfg.name
        write_atomically(files, src, replace_foreign=True)
        c = CController(src, cfg.name, work / f"build-{cfg.name}")
        before = c.state().copy()
        ref = np.zeros(12)
        for i, v in r.reference.items():
            ref[i] = v
        u = c.step(np.zeros(8), ref)
        nonfinite = STATUS_BITS["NONFINITE"][0]
        if not (c.last_status & nonfinite and np.array_equal(c.state(), before) and np.all(u == 0)):
            failures.append(
                f"{r.what}: status {c.last_status}, state max {np.abs(c.state()).max():.3g}, U {u}"
            )
    return Outcome(
        "reproductions: overflow hidden by a clamp",
        len(REPRODUCTIONS),
        not failures,
        "; ".join(failures) or f"all {len(REPRODUCTIONS)} caught by the non-finite guard",
    )


def run(
    iterations: int, seed: int, work: Path, progress=lambda what: None, cfg: Config | None = None
) -> list[Outcome]:
    """Every law in both precisions, the drone's configuration, the firmware's parsers and the
    reproductions of overflows hidden by a clamp; or (`cfg`) the step of that one
    configuration."""
    out = []
    for c in configurations() if cfg is None else [cfg]:
        progress(c.name)
        out.append(fuzz_law(c, iterations, seed, work))
    if cfg is None:
        progress("firmware")
        out.append(fuzz_firmware(iterations, seed, work))
        progress("reproductions")
        out.append(replay_reproductions(work))
    return out

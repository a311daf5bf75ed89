"""The stages wired together: configuration -> law -> files -> compiled controller.

The command line and the tests both go through here, so what is tested is what a user runs.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

from . import laws, nominal
from .build import CController
from .codegen.render import render, write_atomically
from .config import Config, shipped_config_path
from .errors import UserError
from .laws.base import Program
from .targets import Target


def generate(
    cfg: Config,
    warn: Callable[[str], None] | None = None,
    target: str | Target | None = None,
) -> tuple[Program, dict[str, str]]:
    """The law's program and the text of every file generated for `target` (a name or an entry
    of `targets.TARGETS`; default the default target). The design checks run first: with
    `strict` (the default) a failing one refuses the configuration; otherwise each is passed to
    `warn` (stderr by default) and the code is generated anyway."""
    program = laws.build(cfg)
    # Rendering first: a configuration that cannot be printed (a name collision) says so before
    # any flight is judged. Nothing is written here either way.
    files = render(cfg, program, target)
    findings = laws.check(cfg)
    if not findings:  # the per-channel checks pass: fly the whole loop, adaptation included
        findings = nominal.findings(cfg, program)
    errors = [f for f in findings if f.severity == "error"]
    if errors and cfg.strict:
        listed = "; ".join(f"{f.key}: {f.message}" for f in errors)
        count = f"{len(errors)} design checks fail: " if len(errors) > 1 else ""
        raise UserError(f"{cfg.source}: {count}{listed}; set strict = false to generate it anyway")
    for f in findings:
        (warn or _stderr)(f"{cfg.source}: {f.key}: {f.message}")
    return program, files


def shipped_configs() -> tuple[str, ...]:
    """The names of the configurations shipped in `asmcgen/configs/`, each committed as
    `generated/<name>/`."""
    return tuple(sorted(p.stem for p in shipped_config_path("asmc").parent.glob("*.toml")))


def _stderr(message: str) -> None:
    print(f"asmcgen: warning: {message}", file=sys.stderr)


def c_controller(cfg: Config, workdir: Path) -> tuple[Program, CController]:
    """Generate the configuration into `workdir`, compile it with gcc and load it with cffi."""
    program, files = generate(cfg)
    src = Path(workdir) / cfg.name
    write_atomically(files, src)
    return program, CController(src, cfg.name, Path(workdir) / "build")

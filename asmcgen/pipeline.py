"""The stages wired together: configuration -> law -> files -> compiled controller.

The command line and the tests both go through here, so what is tested is what a user runs.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

from . import laws
from .build import CController
from .codegen.render import render, write_atomically
from .config import Config, shipped_config_path
from .errors import UserError
from .laws.base import Program


def generate(cfg: Config, warn: Callable[[str], None] | None = None
             ) -> tuple[Program, dict[str, str]]:
    """The law's program and the text of every generated file. The design checks run first: with
    `strict` (the default) a failing one refuses the configuration; otherwise each is passed to
    `warn` (stderr by default) and the code is generated anyway."""
    findings = laws.check(cfg)
    if findings and cfg.strict:
        more = f" ({len(findings) - 1} more check(s) fail too)" if len(findings) > 1 else ""
        raise UserError(f"{cfg.source}: {findings[0].key}: {findings[0].message}{more}; "
                        f"set strict = false to generate it anyway")
    for f in findings:
        (warn or _stderr)(f"{cfg.source}: {f.key}: {f.message}")
    program = laws.build(cfg)
    return program, render(cfg, program)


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

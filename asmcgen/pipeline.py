"""The stages wired together: configuration -> law -> files -> compiled controller.

The command line and the tests both go through here, so what is tested is what a user runs.
"""

from __future__ import annotations

from pathlib import Path

from . import laws
from .build import CController
from .codegen.render import render, write_atomically
from .config import Config
from .laws.base import Program


def generate(cfg: Config) -> tuple[Program, dict[str, str]]:
    """The law's program and the text of every generated file."""
    program = laws.build(cfg)
    return program, render(cfg, program)


def c_controller(cfg: Config, workdir: Path) -> tuple[Program, CController]:
    """Generate the configuration into `workdir`, compile it with gcc and load it with cffi."""
    program, files = generate(cfg)
    src = Path(workdir) / cfg.name
    write_atomically(files, src)
    return program, CController(src, cfg.name, Path(workdir) / "build")

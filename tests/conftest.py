"""Shared fixtures: configurations and compiled controllers, built once per test session."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from asmcgen import config as cfgmod
from asmcgen import laws, pipeline
from asmcgen.build import CController
from asmcgen.codegen.render import write_atomically
from asmcgen.laws.base import COMMAND_FIELDS, MEASUREMENT_FIELDS, REFERENCE_FIELDS

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_TOML = cfgmod.shipped_config_path("asmc")


def make_config(**changes):
    """The shipped default with dotted-key changes, e.g.
    make_config(**{"asmc.switching": "sign"})."""
    raw = copy.deepcopy(cfgmod.read_toml(DEFAULT_TOML))
    for key, value in changes.items():
        *path, last = key.split(".")
        table = raw
        for part in path:
            table = table.setdefault(part, {})
        table[last] = value
    return cfgmod.parse(raw, "<test>", laws.sections())


@pytest.fixture(scope="session")
def default_config():
    return laws.load_config()


@pytest.fixture(scope="session")
def compiled(tmp_path_factory):
    """(precision, switching) -> (config, program, C controller), compiled on first use."""
    cache = {}

    def get(precision="double", switching="sat"):
        key = (precision, switching)
        if key not in cache:
            cfg = make_config(precision=precision, **{"asmc.switching": switching})
            work = tmp_path_factory.mktemp(f"c-{precision}-{switching}")
            program, controller = pipeline.c_controller(cfg, work)
            cache[key] = (cfg, program, controller)
        return cache[key]

    return get


@pytest.fixture(scope="session")
def compiled_law(tmp_path_factory):
    """(law, precision) -> (config, program, C controller) of the default vehicle under `law`."""
    cache = {}

    def get(law, precision="double"):
        if (law, precision) not in cache:
            cfg = make_config(law=law, name=law, precision=precision)
            work = tmp_path_factory.mktemp(f"c-{law}-{precision}")
            cache[law, precision] = (cfg, *pipeline.c_controller(cfg, work))
        return cache[law, precision]

    return get


def run_cli(*args, cwd=None):
    """`asmcgen ARGS` in a fresh interpreter, as a user runs it."""
    return subprocess.run(
        [sys.executable, "-m", "asmcgen.cli", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
    )


class PoisonedController(CController):
    """The generated C through fresh buffers, NaN-filled before the C sees them: the state at every
    `initialize`, the measurement, reference and command at every `step`. A controller that reads
    a field it did not write, or leaves the command unwritten, returns NaN, not a lucky zero
    (the plain wrapper allocates its buffers once, zero-filled, and reuses them)."""

    def _poisoned(self, ctype: str):
        p = self.ffi.new(ctype)
        buf = self.ffi.buffer(p)
        buf[:] = np.full(len(buf) // np.dtype(self.dtype).itemsize, np.nan, self.dtype).tobytes()
        return p

    def initialize(self) -> None:
        self._state = self._poisoned(f"{self.name}_state *")
        self.x = np.frombuffer(self.ffi.buffer(self._state), dtype=self.dtype)[: self.state_size]
        self._initialize(self._state)

    def step(self, y: np.ndarray, ref: np.ndarray) -> np.ndarray:
        self._y = self._poisoned(f"{self.name}_measurement *")
        self._ref = self._poisoned(f"{self.name}_reference *")
        self._u = self._poisoned(f"{self.name}_command *")
        self.y, self.ref, self.u = (
            self._view(p, f)
            for p, f in (
                (self._y, MEASUREMENT_FIELDS),
                (self._ref, REFERENCE_FIELDS),
                (self._u, COMMAND_FIELDS),
            )
        )
        return super().step(y, ref)


def poisoned_controller(cfg, workdir):
    """(program, PoisonedController) of `cfg`, generated and compiled into `workdir`."""
    program, files = pipeline.generate(cfg)
    src = Path(workdir) / cfg.name
    write_atomically(files, src)
    return program, PoisonedController(src, cfg.name, Path(workdir) / "build")

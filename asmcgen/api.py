"""The public Python API: load a configuration, compile its controller, fly it in your own loop.

    cfg = asmcgen.load_config()                  # or a path to your TOML file
    ctl = asmcgen.compile(cfg)                   # generated C, built with gcc, loaded with cffi
    command, status = ctl.step(measurement, reference)

Every value goes in and out by name, never by position: the C structs order the measurement
z, phi, theta, psi, dz, dphi, dtheta, dpsi, while the plants of `asmcgen.model` order their state
z, dz, phi, dphi, ..., and a positional array is easy to pass in the wrong one. A measurement or
a reference is a mapping keyed by the C field names (`{"z": 1.0, "phi": 0.0, ...}`) or one of the
dataclasses below; the command comes back as a `Command`, the status as named bits.
"""

from __future__ import annotations

import dataclasses
import difflib
import tempfile
import weakref
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import laws, pipeline
from .config import Config
from .laws.base import COMMAND_FIELDS, MEASUREMENT_FIELDS, REFERENCE_FIELDS, STATUS_BITS


@dataclass(frozen=True)
class Measurement:
    """What the controller reads: altitude and Euler angles with their rates (m, rad, /s)."""

    z: float
    phi: float
    theta: float
    psi: float
    dz: float
    dphi: float
    dtheta: float
    dpsi: float


@dataclass(frozen=True)
class Reference:
    """The desired trajectory and its derivatives; what is left out is zero (a set point)."""

    z: float = 0.0
    phi: float = 0.0
    theta: float = 0.0
    psi: float = 0.0
    dz: float = 0.0
    dphi: float = 0.0
    dtheta: float = 0.0
    dpsi: float = 0.0
    ddz: float = 0.0
    ddphi: float = 0.0
    ddtheta: float = 0.0
    ddpsi: float = 0.0


@dataclass(frozen=True)
class Command:
    """U1 (total thrust, N) and U2..U4 (N; the moments are L*U2, L*U3, f*U4, eq. 11)."""

    U1: float
    U2: float
    U3: float
    U4: float

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Status:
    """The bits the step returned, by name. `ok` is true when none is set."""

    bits: int

    @property
    def ok(self) -> bool:
        return self.bits == 0

    @property
    def nonfinite(self) -> bool:
        """A non-finite input or result: the state was left untouched, the command held."""
        return bool(self.bits & STATUS_BITS["NONFINITE"][0])

    @property
    def tilt_floor(self) -> bool:
        """|cos(phi) cos(theta)| was clamped to guards.cos_floor (Assumption 2)."""
        return bool(self.bits & STATUS_BITS["TILT_FLOOR"][0])

    @property
    def saturated(self) -> bool:
        """A command was clamped to guards.u_min / u_max."""
        return bool(self.bits & STATUS_BITS["SATURATED"][0])

    def names(self) -> tuple[str, ...]:
        """The names of the bits set, e.g. ("TILT_FLOOR",)."""
        return tuple(name for name, (value, _) in STATUS_BITS.items() if self.bits & value)


Fields = Mapping[str, float] | Measurement | Reference


def _values(given: Fields, names: tuple[str, ...], what: str, required: bool) -> np.ndarray:
    """`given` as an array in the C struct's field order; a name not in `names` is an error."""
    if dataclasses.is_dataclass(given) and not isinstance(given, type):
        given = dataclasses.asdict(given)
    if not isinstance(given, Mapping):
        raise TypeError(
            f"{what}: expected a mapping of field names or a dataclass, got {type(given).__name__}"
        )
    for key in given:
        if key not in names:
            near = difflib.get_close_matches(str(key), names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise ValueError(f"{what}: unknown field {key!r}{hint} (fields: {', '.join(names)})")
    missing = [n for n in names if n not in given]
    if required and missing:
        raise ValueError(f"{what}: missing field(s) {', '.join(missing)}")
    return np.array([float(given.get(n, 0.0)) for n in names])


class Controller:
    """A compiled controller of one configuration: the generated C, loaded through cffi.

    Each `Controller` is its own instance of the C state; `reset()` calls `NAME_initialize`."""

    measurement_fields = MEASUREMENT_FIELDS
    reference_fields = REFERENCE_FIELDS
    command_fields = COMMAND_FIELDS

    def __init__(self, cfg: Config, workdir: str | Path | None = None):
        if workdir is None:
            tmp = tempfile.TemporaryDirectory(prefix="asmcgen-")
            # The loaded library stays mapped after its file is removed; the folder goes with
            # the controller.
            weakref.finalize(self, tmp.cleanup)
            workdir = tmp.name
        self.config = cfg
        self.sample_time = cfg.sample_time
        self.program, self._c = pipeline.c_controller(cfg, Path(workdir))
        self._arrays = [(a.name, len(a.element_names)) for a in self.program.states]

    def step(self, measurement: Fields, reference: Fields) -> tuple[Command, Status]:
        """One sample: the command from the state held now; then the state advances."""
        y = _values(measurement, MEASUREMENT_FIELDS, "measurement", required=True)
        ref = _values(reference, REFERENCE_FIELDS, "reference", required=False)
        u = self._c.step(y, ref)
        return Command(*(float(v) for v in u)), Status(int(self._c.last_status))

    @property
    def state(self) -> dict[str, tuple[float, ...]]:
        """The law's state arrays by name, e.g. {"beta": (8 values), "delta": (4 values)}."""
        x = self._c.state()
        out, i = {}, 0
        for name, size in self._arrays:
            out[name] = tuple(float(v) for v in x[i : i + size])
            i += size
        return out

    @state.setter
    def state(self, arrays: Mapping[str, Any]) -> None:
        """Overwrite some or all state arrays, each given whole."""
        x = self._c.state()
        i = 0
        sizes = dict(self._arrays)
        for name in arrays:
            if name not in sizes:
                raise ValueError(f"state: unknown array {name!r} (arrays: {', '.join(sizes)})")
        for name, size in self._arrays:
            if name in arrays:
                v = np.asarray(arrays[name], dtype=float).ravel()
                if v.size != size:
                    raise ValueError(f"state: {name} has {size} elements, got {v.size}")
                x[i : i + size] = v
            i += size
        self._c.set_state(x)

    def reset(self) -> None:
        """Back to the initial state (the configured initial estimates)."""
        self._c.initialize()


def load_config(path: str | Path | None = None) -> Config:
    """Read and validate a configuration; None is the shipped default (the paper's Tables 1-2).
    A bad file raises `asmcgen.UserError` with one line naming the file and the key."""
    return laws.load_config(path)


def compile(cfg: Config, workdir: str | Path | None = None) -> Controller:  # noqa: A001
    """Generate the configuration's C, build it with gcc and load it. The files go to
    `workdir` (kept) or to a temporary folder removed with the controller."""
    return Controller(cfg, workdir)

"""The closed loop in C for many vehicles: the generated controller, the plant printed from its
CasADi model by the same printer as the law, sinusoidal disturbances and a constant reference.
No Python in the inner loop: one call flies a whole block of runs and writes into numpy arrays.

The plant takes the vehicle as run-time parameters, so one compiled runner serves every sampled
vehicle of a Monte Carlo campaign.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, fields
from pathlib import Path

import casadi as ca
import cffi
import numpy as np

from . import __version__
from .build import host_command
from .codegen.printer import Printer, wrap
from .codegen.render import CASADI_VERSION, LINE_LIMIT, environment
from .config import Config, Vehicle
from .laws.base import MEASUREMENT_FIELDS, REFERENCE_FIELDS
from .model import rk4_expr
from .pipeline import generate
from .plants import PLANTS

VEHICLE_FIELDS = tuple(f.name for f in fields(Vehicle))
OUT_FIELDS = ("iae_z", "iae_phi", "iae_theta", "iae_psi",
              "final_e_z", "final_e_phi", "final_e_theta", "final_e_psi",
              "max_U1", "max_U2", "max_U3", "max_U4",
              "max_e_z", "max_e_phi", "max_e_theta", "max_e_psi", "diverged", "steps_flown")
_CDEF = """
void {name}_batch(long n, long steps, long window_start, const double *vehicles,
                  const double *dist, const double *ref, const double *bounds, double *out);
void {name}_trajectory(long steps, long every, const double *v, const double *d,
                       const double *ref, const double *sigma, unsigned long long seed,
                       long nest, double *xs, double *us, double *est);
"""


def plant_lines(kind: str, sample_time: float, substeps: int
                ) -> tuple[list[str], list[str], list[str]]:
    """C statements of x_next = RK4 step and of y = measure(x), over the symbols x[i], U[i],
    v[i] (the vehicle's fields) and dv[j*ND + i], disturbance channel i at the j-th of the
    2*substeps + 1 stage times t + j*h/(2*substeps). The runner computes those values, so the
    printed step calls no sine."""
    plant = PLANTS[kind]
    states, xdot, measure = plant.states, plant.xdot, plant.measurement
    nd = len(plant.disturbances)
    x = ca.vertcat(*[ca.SX.sym(f"x[{i}]") for i in range(len(states))])
    U = ca.vertcat(*[ca.SX.sym(f"U[{i}]") for i in range(4)])
    t = ca.SX.sym("t")
    # the vehicle's fields as symbols: the models are written for numbers and symbols alike
    fields_sx = [ca.SX.sym(f"v[{i}]") for i in range(len(VEHICLE_FIELDS))]
    v = Vehicle(*fields_sx)  # type: ignore[arg-type]  # symbols where Vehicle declares floats
    dv = [ca.SX.sym(f"dv[{i}]") for i in range((2 * substeps + 1) * nd)]
    half = sample_time / (2 * substeps)

    def dist(tt):
        offset = float(ca.evalf(ca.substitute(tt, t, 0)))   # tt = t + offset, a stage time
        j = int(round(offset / half))
        return ca.vertcat(*dv[j * nd:(j + 1) * nd])
    x_next = rk4_expr(lambda xx, tt: xdot(v, xx, U, dist(tt)), x, t, sample_time, substeps)
    printer = Printer(real="double", precision="double", helper_prefix="plant_")
    step = printer.assignments([(f"x_next[{i}]", x_next[i], False) for i in range(x.numel())])
    y = measure(x)
    meas = printer.assignments([(f"y[{i}]", y[i], False) for i in range(len(MEASUREMENT_FIELDS))])
    width = LINE_LIMIT - 4   # the template indents each statement by 4
    return ([w for line in step for w in wrap(line, width)],
            [w for line in meas for w in wrap(line, width)], printer.helpers())


def runner_source(cfg: Config, kind: str = "paper", substeps: int = 1) -> str:
    plant = PLANTS[kind]
    title, states, channels = plant.title, plant.states, plant.disturbances
    step, meas, helpers = plant_lines(kind, cfg.sample_time, substeps)
    env = environment()
    return env.get_template("batch.c.j2").render(
        name=cfg.name, real=f"{cfg.name}_real", plant_title=title, substeps=substeps,
        sample_time=repr(float(cfg.sample_time)), sample_time_doc=repr(cfg.sample_time),
        nx=len(states), nd=len(channels), nv=len(VEHICLE_FIELDS), states=states,
        stages=2 * substeps + 1,
        vehicle_fields=VEHICLE_FIELDS, nout=len(OUT_FIELDS), out_fields=OUT_FIELDS,
        plant_lines=step, measure_lines=meas, helpers=helpers, measurement=MEASUREMENT_FIELDS,
        reference=REFERENCE_FIELDS, generator_version=__version__,
        casadi_version=CASADI_VERSION, config_sha256=cfg.sha256())


@dataclass(frozen=True)
class Sources:
    """Everything a worker needs to build the runner: file name -> text."""

    name: str
    files: dict[str, str]

    def key(self) -> str:
        h = hashlib.sha256()
        for k in sorted(self.files):
            h.update(k.encode() + b"\0" + self.files[k].encode() + b"\0")
        return h.hexdigest()[:16]


def sources(cfg: Config, kind: str = "paper", substeps: int = 1) -> Sources:
    _, files = generate(cfg)
    out = {k: v for k, v in files.items() if k.endswith((".c", ".h"))}
    out[f"{cfg.name}_batch.c"] = runner_source(cfg, kind, substeps)
    return Sources(cfg.name, out)


class BatchRunner:
    """The runner compiled with gcc (-O2, the project's warnings) and loaded through cffi."""

    def __init__(self, src: Sources, work: Path):
        self.name = src.name
        work = Path(work)
        lib = work / f"lib{src.name}_batch-{src.key()}.so"
        if not lib.is_file():
            # Each process builds in its own folder and renames the library into place, so
            # workers sharing `work` (a cluster's cache) never read each other's half-written
            # files.
            work.mkdir(parents=True, exist_ok=True)
            own = Path(tempfile.mkdtemp(prefix=".build-", dir=work))
            try:
                for fname, text in src.files.items():
                    (own / fname).write_text(text)
                cs = [str(own / f) for f in src.files if f.endswith(".c")]
                cmd = host_command(cs, str(own / lib.name), shared=True)
                proc = subprocess.run(cmd, capture_output=True, text=True)
                if proc.returncode != 0:
                    raise RuntimeError(f"compiling the batch runner failed:\n{proc.stderr}")
                os.replace(own / lib.name, lib)
            finally:
                shutil.rmtree(own, ignore_errors=True)
        self.ffi = cffi.FFI()
        self.ffi.cdef(_CDEF.format(name=src.name))
        self.lib = self.ffi.dlopen(str(lib))

    def _ptr(self, a: np.ndarray):
        return self.ffi.cast("double *", a.ctypes.data)

    def run(self, steps: int, window_start: int, vehicles: np.ndarray, dist: np.ndarray,
            ref: np.ndarray, bounds: np.ndarray) -> np.ndarray:
        """(n, len(OUT_FIELDS)) results of n runs; max |e| is taken from sample window_start on."""
        vehicles = np.ascontiguousarray(vehicles, dtype=float)
        dist = np.ascontiguousarray(dist, dtype=float)
        ref = np.ascontiguousarray(ref, dtype=float)
        bounds = np.ascontiguousarray(bounds, dtype=float)
        n = len(vehicles)
        out = np.empty((n, len(OUT_FIELDS)))
        getattr(self.lib, f"{self.name}_batch")(n, steps, window_start, self._ptr(vehicles),
                                                self._ptr(dist),
                                                self._ptr(ref), self._ptr(bounds),
                                                self._ptr(out))
        return out

    def trajectory(self, steps: int, vehicle: np.ndarray, dist: np.ndarray, ref: np.ndarray,
                   nx: int, sigma: np.ndarray | None = None, seed: int = 0, every: int = 1,
                   n_estimates: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One vehicle: (x, U, estimates) every `every` samples. With `sigma` (8 values) the
        controller reads the measurement plus seeded Gaussian noise of those deviations."""
        vehicle = np.ascontiguousarray(vehicle, dtype=float)
        dist = np.ascontiguousarray(dist, dtype=float)
        ref = np.ascontiguousarray(ref, dtype=float)
        rows = steps // every + 1
        xs, us = np.empty((rows, nx)), np.empty((rows, 4))
        est = np.empty((rows, max(n_estimates, 1)))
        sig = None if sigma is None else np.ascontiguousarray(sigma, dtype=float)
        noise = self.ffi.NULL if sig is None else self._ptr(sig)
        getattr(self.lib, f"{self.name}_trajectory")(
            steps, every, self._ptr(vehicle), self._ptr(dist), self._ptr(ref), noise, seed,
            n_estimates, self._ptr(xs), self._ptr(us), self._ptr(est))
        return xs, us, est[:, :n_estimates]

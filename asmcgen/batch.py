"""The closed loop in C for many vehicles: the generated controller, the plant printed from its
CasADi model by the same printer as the law, sinusoidal disturbances and the scenario's reference
generator (`reference.Generator`: steps, ramps, sinusoids, waypoints), printed in C.
No Python in the inner loop: one call flies a whole block of runs and writes into numpy arrays.

The plant takes the vehicle as run-time parameters, so one compiled runner serves every sampled
vehicle of a Monte Carlo campaign.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path

import casadi as ca
import cffi
import numpy as np

from . import __version__, tools
from .build import host_command
from .codegen.printer import Printer, wrap
from .codegen.render import CASADI_VERSION, LINE_LIMIT, environment
from .config import Config, Vehicle
from .errors import UserError
from .laws.base import (
    COMMAND_FIELDS,
    MEASUREMENT_FIELDS,
    REFERENCE_FIELDS,
    Assign,
    Program,
    StateElement,
)
from .model import rk4_expr, rotor_saturation
from .pipeline import generate
from .plants import PLANTS
from .reference import Generator

VEHICLE_FIELDS = tuple(f.name for f in fields(Vehicle))
OUT_FIELDS = (
    "iae_z",
    "iae_phi",
    "iae_theta",
    "iae_psi",
    "final_e_z",
    "final_e_phi",
    "final_e_theta",
    "final_e_psi",
    "max_U1",
    "max_U2",
    "max_U3",
    "max_U4",
    "max_e_z",
    "max_e_phi",
    "max_e_theta",
    "max_e_psi",
    "diverged",
    "steps_flown",
)
_CDEF = """
void {name}_batch(long n, long steps, long window_start, const double *vehicles,
                  const double *dist, const double *ref, const double *bounds, double *out,
                  const double *sigma, unsigned long long seed);
void {name}_lanes(long n, long steps, long window_start, const double *vehicles,
                  const double *dist, const double *ref, const double *bounds, double *out);
void {name}_batch_reference(const double *g, double t, double *r);
int {name}_batch_reference_varies(const double *g);
void {name}_noise(unsigned long long seed, long n, double *out);
void {name}_trajectory(long steps, long every, const double *v, const double *d,
                       const double *ref, const double *sigma, unsigned long long seed,
                       long nest, double *xs, double *us, double *est);
"""


def reference_parameters(ref) -> np.ndarray:
    """What the runner's `ref` argument takes: the numbers of a `reference.Generator`, or of a
    constant reference given as its 12 fields (their derivatives zero)."""
    gen = ref if isinstance(ref, Generator) else Generator.constant(ref)
    return np.ascontiguousarray(gen.packed(), dtype=float)


def plant_expr(
    kind: str,
    sample_time: float,
    substeps: int,
    x: ca.SX,
    U: ca.SX,
    v: Vehicle,
    dv: Callable[[int], str],
) -> ca.SX:
    """x_next, one sample of the plant by RK4 with U held, over symbols chosen by the caller:
    x the state, U the command, v the vehicle's fields and the symbol named dv(j*ND + i)
    disturbance channel i at the j-th of the 2*substeps + 1 stage times t + j*h/(2*substeps),
    made for the stages RK4 evaluates, once each."""
    plant = PLANTS[kind]
    xdot, nd = plant.xdot, len(plant.disturbances)
    t = ca.SX.sym("t")
    half = sample_time / (2 * substeps)
    stages: dict[int, ca.SX] = {}

    def dist(tt):
        offset = float(ca.evalf(ca.substitute(tt, t, 0)))  # tt = t + offset, a stage time
        j = int(round(offset / half))
        if j not in stages:
            stages[j] = ca.vertcat(*[ca.SX.sym(dv(j * nd + i)) for i in range(nd)])
        return stages[j]

    # The rotors saturate at the vehicle's [thrust_min, thrust_max], a run-time parameter: an
    # infinite thrust_max passes U through unchanged.
    Usat = rotor_saturation(v, U)
    return rk4_expr(lambda xx, tt: xdot(v, xx, Usat, dist(tt)), x, t, sample_time, substeps)


BODY_INDENT = "    "  # of a statement in a C function's body


def plant_lines(
    kind: str, sample_time: float, substeps: int
) -> tuple[list[str], list[str], list[str]]:
    """C statements of x_next = RK4 step and of y = measure(x), indented as a function's body
    and wrapped to the line limit, over the symbols x[i], U[i],
    v[i] (the vehicle's fields) and dv[j*ND + i], disturbance channel i at the j-th of the
    2*substeps + 1 stage times t + j*h/(2*substeps). The runner computes those values, so the
    printed step calls no sine."""
    plant = PLANTS[kind]
    states, measure = plant.states, plant.measurement
    x = ca.vertcat(*[ca.SX.sym(f"x[{i}]") for i in range(len(states))])
    U = ca.vertcat(*[ca.SX.sym(f"U[{i}]") for i in range(len(COMMAND_FIELDS))])
    # the vehicle's fields as symbols: the models are written for numbers and symbols alike
    fields_sx = [ca.SX.sym(f"v[{i}]") for i in range(len(VEHICLE_FIELDS))]
    v = Vehicle(*fields_sx)  # type: ignore[arg-type]  # symbols where Vehicle declares floats
    x_next = plant_expr(kind, sample_time, substeps, x, U, v, lambda k: f"dv[{k}]")
    printer = Printer(real="double", precision="double", helper_prefix="plant_")
    step = printer.assignments([(f"x_next[{i}]", x_next[i], False) for i in range(x.numel())])
    y = measure(x)
    meas = printer.assignments([(f"y[{i}]", y[i], False) for i in range(len(MEASUREMENT_FIELDS))])
    width = LINE_LIMIT - len(BODY_INDENT)
    return (
        [BODY_INDENT + w for line in step for w in wrap(line, width)],
        [BODY_INDENT + w for line in meas for w in wrap(line, width)],
        printer.helpers(),
    )


def runner_source(cfg: Config, kind: str = "paper", substeps: int = 1) -> str:
    plant = PLANTS[kind]
    title, states, channels = plant.title, plant.states, plant.disturbances
    step, meas, helpers = plant_lines(kind, cfg.sample_time, substeps)
    env = environment()
    return env.get_template("batch.c.j2").render(
        name=cfg.name,
        real=f"{cfg.name}_real",
        plant_title=title,
        substeps=substeps,
        sample_time=repr(float(cfg.sample_time)),
        sample_time_doc=repr(cfg.sample_time),
        nx=len(states),
        nd=len(channels),
        nv=len(VEHICLE_FIELDS),
        states=states,
        stages=2 * substeps + 1,
        vehicle_fields=VEHICLE_FIELDS,
        nout=len(OUT_FIELDS),
        out_fields=OUT_FIELDS,
        plant_lines=step,
        measure_lines=meas,
        helpers=helpers,
        measurement=MEASUREMENT_FIELDS,
        reference=REFERENCE_FIELDS,
        generator_version=__version__,
        casadi_version=CASADI_VERSION,
        config_sha256=cfg.sha256(),
    )


# The lane loop's instruction sets: name -> (lanes per group, gcc flags, the CPU flag of
# /proc/cpuinfo that the machine needs). "off" is the portable scalar path, whose template
# has no OpenMP pragma; the vector ones need -fopenmp-simd for theirs (the `omp simd` lane loop
# and libmvec's `declare simd` cos and sin).
ISAS = {
    "off": (1, (), None),
    "sse2": (2, ("-msse2", "-fopenmp-simd"), "sse2"),
    "avx2": (4, ("-mavx2", "-fopenmp-simd"), "avx2"),
    "avx512": (8, ("-mavx512f", "-mprefer-vector-width=512", "-fopenmp-simd"), "avx512f"),
}
SIMD_CHOICES = ("auto",) + tuple(ISAS)
# No -ffast-math: the lanes compute the scalar loop's arithmetic operation for operation, and
# none of these flags changes a value. -fno-math-errno lets gcc treat cos as a pure function
# (computed once where the controller and the plant ask for the same value, and vectorizable);
# -fno-trapping-math (no floating-point trap is ever enabled) and -fallow-store-data-races (the
# lane arrays are the function's own locals, no other thread sees them) let it turn the selects
# into blends; -ffp-contract=off: no fused multiply-add changes a result unseen.
LANE_FLAGS = (
    "-fno-math-errno",
    "-fno-trapping-math",
    "-fallow-store-data-races",
    "-ffp-contract=off",
)


CPUINFO = Path("/proc/cpuinfo")


def cpu_flags() -> set[str]:
    """The CPU's flags from the `flags` line of CPUINFO (x86's); none where the file is missing
    or has no such line (an ARM kernel lists `Features` instead)."""
    try:
        text = CPUINFO.read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.partition(":")[2].split())
    return set()


def machine_isa() -> str:
    """The widest lane loop this machine runs: AVX-512, AVX2, SSE2 on x86-64; scalar elsewhere."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return "off"
    have = cpu_flags()
    for isa in ("avx512", "avx2", "sse2"):
        if ISAS[isa][2] in have:
            return isa
    return "off"


def resolve_simd(simd: str) -> str:
    """`auto` -> the machine's widest instruction set; any other choice must run here."""
    if simd not in SIMD_CHOICES:
        raise UserError(f"--simd {simd!r}: choose one of {', '.join(SIMD_CHOICES)}")
    if simd == "auto":
        return machine_isa()
    need = ISAS[simd][2]
    if need is not None and (
        platform.machine().lower() not in ("x86_64", "amd64") or need not in cpu_flags()
    ):
        raise UserError(f"--simd {simd}: this machine has no {need}")
    return simd


def lanes_source(cfg: Config, program: Program, kind: str, substeps: int, isa: str) -> str:
    """The lane loop (`templates/batch_lanes.c.j2`): the law's program and the plant's RK4 step
    printed over structure-of-arrays lanes, W = ISAS[isa][0] vehicles per group."""
    model = PLANTS[kind]
    title, states, measure = model.title, model.states, model.measurement
    channels = model.disturbances
    nd, nx = len(channels), len(states)
    lanes = ISAS[isa][0]
    X = ca.vertcat(*[ca.SX.sym(f"X[{i}][l]") for i in range(nx)])
    y = measure(X)
    f = program.function()
    nb = program.state_size()
    Bs = ca.vertcat(*[ca.SX.sym(f"B[{j}][l]") for j in range(nb)])  # 0 x 1 when nb is 0
    ref = ca.vertcat(*[ca.SX.sym(f"ref[{i}]") for i in range(len(REFERENCE_FIELDS))])
    K = ca.vertcat(*[ca.SX.sym(f"K_{c.name}") for c in program.constants])
    u, b_next = f(y, ref, Bs, K)
    printer = Printer(real="double", precision="double", helper_prefix="lane_")
    controller = printer.assignments(
        [(f"y{i}", y[i], True) for i in range(len(MEASUREMENT_FIELDS))]
        + [(f"cmd{i}", u[i], True) for i in range(len(COMMAND_FIELDS))]
        + [(f"nb{j}", b_next[j], True) for j in range(nb)]
    )
    U = ca.vertcat(*[ca.SX.sym(f"u{i}") for i in range(len(COMMAND_FIELDS))])
    lane_fields = [ca.SX.sym(f"V[{i}][l]") for i in range(len(VEHICLE_FIELDS))]
    v = Vehicle(*lane_fields)  # type: ignore[arg-type]  # symbols where Vehicle declares floats
    x_next = plant_expr(kind, cfg.sample_time, substeps, X, U, v, lambda k: f"dv{k}")
    plant = printer.assignments([(f"xn{i}", x_next[i], True) for i in range(nx)])
    # The law commits its results in statement order; the guard sums them in that order.
    names = program.state_names()
    index = {
        StateElement(a.name, i): names.index(n)
        for a in program.states
        for i, n in enumerate(a.element_names)
    }
    commits = [
        index[st.target]
        for st in program.statements
        if isinstance(st, Assign) and isinstance(st.target, StateElement)
    ]
    env = environment()
    isa_doc = {
        "off": "scalar, portable C",
        "sse2": "x86-64 SSE2",
        "avx2": "x86-64 AVX2",
        "avx512": "x86-64 AVX-512",
    }[isa]
    return env.get_template("batch_lanes.c.j2").render(
        name=cfg.name,
        law_title=program.title,
        plant_title=title,
        substeps=substeps,
        lanes=lanes,
        isa_doc=isa_doc,
        sample_time=repr(float(cfg.sample_time)),
        sample_time_doc=repr(cfg.sample_time),
        nx=nx,
        nd=nd,
        nv=len(VEHICLE_FIELDS),
        nb=nb,
        states=states,
        law_states=names,
        stages=2 * substeps + 1,
        vehicle_fields=VEHICLE_FIELDS,
        nout=len(OUT_FIELDS),
        constants=[
            {"name": f"K_{c.name}", "value": printer.literal(c.value)} for c in program.constants
        ],
        law_initial=[printer.literal(x) for x in program.initial_state()],
        controller_lines=controller,
        plant_lines=plant,
        helpers=printer.helpers(),
        guarded=cfg.guards.nonfinite,
        inputs=[f"y{i}" for i in range(len(MEASUREMENT_FIELDS))]
        + [f"ref[{i}]" for i in range(len(REFERENCE_FIELDS))],
        results=[f"cmd{i}" for i in range(len(COMMAND_FIELDS))] + [f"nb{j}" for j in commits],
        generator_version=__version__,
        casadi_version=CASADI_VERSION,
        config_sha256=cfg.sha256(),
    )


@dataclass(frozen=True)
class Sources:
    """Everything a worker needs to build the runner: file name -> text, and the instruction set
    of the lane loop (`isa`, a key of ISAS; None: no lane loop, the scalar `_batch` only)."""

    name: str
    files: dict[str, str]
    isa: str | None = None

    def key(self) -> str:
        """SHA-256 of every file (name and text) and of the compiler flags: the library's name
        in a cache, so that a change to any of them builds it anew."""
        h = hashlib.sha256()
        for k in sorted(self.files):
            h.update(k.encode() + b"\0" + self.files[k].encode() + b"\0")
        h.update(repr(self.flags()).encode())
        return h.hexdigest()

    def flags(self) -> tuple[str, ...]:
        if self.isa is None:
            return ()
        return LANE_FLAGS + ISAS[self.isa][1]


def sources(
    cfg: Config, kind: str = "paper", substeps: int = 1, simd: str | None = None
) -> Sources:
    """The runner's files; with `simd` (a choice of SIMD_CHOICES) also the lane loop, which
    `BatchRunner.run` then flies. Lane loops need a double-precision law."""
    program, files = generate(cfg)
    out = {k: v for k, v in files.items() if k.endswith((".c", ".h"))}
    out[f"{cfg.name}_batch.c"] = runner_source(cfg, kind, substeps)
    isa = None
    if simd is not None and cfg.precision == "double":
        isa = resolve_simd(simd)
        out[f"{cfg.name}_lanes.c"] = lanes_source(cfg, program, kind, substeps, isa)
    return Sources(cfg.name, out, isa)


class BatchRunner:
    """The runner compiled with gcc (-O2, the project's warnings) and loaded through cffi."""

    def __init__(self, src: Sources, work: Path):
        self.name = src.name
        if src.isa is not None:
            resolve_simd(src.isa)  # a cluster worker without the instruction set says so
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
                cmd = host_command([*src.flags(), *cs], str(own / lib.name), shared=True)
                tools.run(cmd, what="compiling the batch runner")
                os.replace(own / lib.name, lib)
            finally:
                shutil.rmtree(own, ignore_errors=True)
        self.isa = src.isa
        self.ffi = cffi.FFI()
        self.ffi.cdef(_CDEF.format(name=src.name))
        self.lib = self.ffi.dlopen(str(lib))
        self.library = lib

    def _ptr(self, a: np.ndarray):
        return self.ffi.cast("double *", a.ctypes.data)

    def run(
        self,
        steps: int,
        window_start: int,
        vehicles: np.ndarray,
        dist: np.ndarray,
        ref: Generator | np.ndarray,
        bounds: np.ndarray,
        sigma: np.ndarray | None = None,
        seed: int = 0,
        loop: str | None = None,
    ) -> np.ndarray:
        """(n, len(OUT_FIELDS)) results of n runs; max |e| is taken from sample window_start on.
        `ref`: a `reference.Generator`, or a constant reference's 12 fields
        (`reference_parameters`).
        With `sigma` (8 values) each run's controller reads seeded Gaussian measurement noise of
        those deviations, run r from the stream seed + r. Flown by the lane loop when the sources
        have one and there is no noise, else (or with loop="batch") by the one-vehicle-at-a-time
        loop."""
        vehicles = np.ascontiguousarray(vehicles, dtype=float)
        dist = np.ascontiguousarray(dist, dtype=float)
        ref = reference_parameters(ref)
        bounds = np.ascontiguousarray(bounds, dtype=float)
        n = len(vehicles)
        out = np.empty((n, len(OUT_FIELDS)))
        if loop != "batch" and self.isa is not None and sigma is None:
            getattr(self.lib, f"{self.name}_lanes")(
                n,
                steps,
                window_start,
                self._ptr(vehicles),
                self._ptr(dist),
                self._ptr(ref),
                self._ptr(bounds),
                self._ptr(out),
            )
            return out
        sig = None if sigma is None else np.ascontiguousarray(sigma, dtype=float)
        noise = self.ffi.NULL if sig is None else self._ptr(sig)
        getattr(self.lib, f"{self.name}_batch")(
            n,
            steps,
            window_start,
            self._ptr(vehicles),
            self._ptr(dist),
            self._ptr(ref),
            self._ptr(bounds),
            self._ptr(out),
            noise,
            seed,
        )
        return out

    def trajectory(
        self,
        steps: int,
        vehicle: np.ndarray,
        dist: np.ndarray,
        ref: Generator | np.ndarray,
        nx: int,
        sigma: np.ndarray | None = None,
        seed: int = 0,
        every: int = 1,
        n_estimates: int = 0,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One vehicle: (x, U, estimates) every `every` samples. With `sigma` (8 values) the
        controller reads the measurement plus seeded Gaussian noise of those deviations."""
        vehicle = np.ascontiguousarray(vehicle, dtype=float)
        dist = np.ascontiguousarray(dist, dtype=float)
        ref = reference_parameters(ref)
        rows = steps // every + 1
        xs, us = np.empty((rows, nx)), np.empty((rows, len(COMMAND_FIELDS)))
        est = np.empty((rows, n_estimates))
        sig = None if sigma is None else np.ascontiguousarray(sigma, dtype=float)
        noise = self.ffi.NULL if sig is None else self._ptr(sig)
        getattr(self.lib, f"{self.name}_trajectory")(
            steps,
            every,
            self._ptr(vehicle),
            self._ptr(dist),
            self._ptr(ref),
            noise,
            seed,
            n_estimates,
            self._ptr(xs),
            self._ptr(us),
            self._ptr(est),
        )
        return xs, us, est

    def reference_varies(self, ref) -> int:
        """`NAME_batch_reference_varies`: 1 for a reference that changes with time (a ramp, a
        sinusoid, two waypoints or more), which the loops compute at every sample; 0 for a
        constant one, computed once per run."""
        g = reference_parameters(ref)
        return int(getattr(self.lib, f"{self.name}_batch_reference_varies")(self._ptr(g)))

    def noise(self, seed: int, n: int) -> np.ndarray:
        """The first n standard Gaussians of the runner's noise stream from `seed`
        (`NAME_noise`): run r of `run` with `sigma` reads sigma_i times value 8 k + i at sample
        k of the stream seed + r 0x9E3779B97F4A7C15, and `trajectory` that of `seed`."""
        out = np.empty(n)
        getattr(self.lib, f"{self.name}_noise")(seed, n, self._ptr(out))
        return out

    def reference(self, ref, t: np.ndarray) -> np.ndarray:
        """The runner's reference (`NAME_batch_reference`) at the times t: (len(t), 12)."""
        g = reference_parameters(ref)
        out = np.empty((len(t), len(REFERENCE_FIELDS)))
        fn = getattr(self.lib, f"{self.name}_batch_reference")
        for k, tk in enumerate(np.asarray(t, dtype=float)):
            fn(self._ptr(g), float(tk), self._ptr(out[k]))
        return out

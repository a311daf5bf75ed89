"""The nominal flight at generate time: a design check of every gain, adaptation included.

The per-channel checks of each law (`laws.<law>.check`) look at the linear part of the sampled
loop: for ASMC the reaching gain k and the slope c. They cannot see the adaptation (gamma,
lambda): an estimate that grows during a manoeuvre adds its own gain to the loop (beta_hat times
the regressor c de in eqs. 29, 39, 41), and the loop that was stable with beta_hat = beta0 stops
being so. Rather than linearize that along a trajectory, this module flies it: the law's own
CasADi function (every constant a run-time parameter, the exact arithmetic of the emitted step)
and the paper's control model, eqs. (9) and (15), with the nominal [vehicle], the rotors
saturated at their range when `thrust_max` is given, printed into C once per law *structure* and
cached, so a check costs a few milliseconds of C (the whole 20 s scenario at 1 kHz) and no
compilation once the structure is known.

What it reports:
- divergence: a non-finite value, an error beyond `DIVERGED` (50 m, 1.5 rad, the Monte Carlo's
  limits), or an error over the last quarter of the flight larger than the initial one and
  than ten times the scenario's bound (a loop that does not settle);
- warnings: a peak command beyond what the rotors can deliver, thrust U1 below zero.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from dataclasses import dataclass, fields
from pathlib import Path

import casadi as ca
import cffi
import numpy as np

from . import tools
from .build import host_compiler
from .codegen.printer import Printer
from .codegen.render import C_STANDARD
from .config import Config, Vehicle
from .laws.base import Finding, Program
from .model import paper_measurement, paper_xdot, rk4_expr, rotor_saturation
from .sim import AXES, DIVERGENCE, UNITS, Scenario, scenario_of

DIVERGED = DIVERGENCE  # m, rad: every flight's divergence limits
VEHICLE_FIELDS = tuple(f.name for f in fields(Vehicle))
# out[]: per channel max |e|, max |e| over the last quarter, max |U|; then min U1, the step at
# which the flight first failed (-1: it did not) and the channel that did; then per channel the
# step at which it failed (-1: it did not), why (FAILURE_REASONS) and its |e| (or |U|) there.
_OUT = 4 * 3 + 3 + 3 * 4
FAILURE_REASONS = ("beyond", "command", "settle", "nonfinite")

_CDEF = """
void fly(long steps, double h, const double *v, const double *p, const double *s0,
         const double *ref, const double *limit, double *out);
"""

_TEMPLATE = """\
#include <math.h>
#include <string.h>

{helpers}

static void law(const double *y, const double *r, const double *s, const double *p, double *u,
                double *s_next)
{{
{law}
}}

static void plant(const double *x, const double *U, const double *v, double t, double h,
                  double *x_next)
{{
{plant}
}}

static void measure(const double *x, double *y)
{{
{measure}
}}

void fly(long steps, double h, const double *v, const double *p, const double *s0,
         const double *ref, const double *limit, double *out)
{{
    double x[8], xn[8], y[8], u[4], s[{ns}], sn[{ns}], e0[4];
    int failed = 0;
    memset(x, 0, sizeof x);
    memcpy(s, s0, sizeof s);
    memset(out, 0, {nout} * sizeof(double));
    out[12] = INFINITY;
    out[13] = -1.0;
    out[14] = -1.0;
    for (int i = 0; i < 4; ++i) {{
        out[15 + i] = -1.0;
    }}
    /* A failing channel is recorded and the flight goes on, so that every channel that fails
     * is reported; it ends when all have failed or a value is no longer finite. */
    for (long k = 0; k <= steps; ++k) {{
        const double *rk = ref + 12 * k;
        int finite = 1;
        measure(x, y);
        law(y, rk, s, p, u, sn);
        for (int i = 0; i < 4; ++i) {{
            const double e = fabs(rk[i] - y[i]);
            int why = -1;
            if (k == 0) {{
                e0[i] = e;
            }}
            finite = finite && isfinite(e) && isfinite(u[i]);
            if (out[15 + i] >= 0.0) {{
                continue;
            }}
            out[i] = fmax(out[i], e);
            if (4 * k >= 3 * steps) {{
                out[4 + i] = fmax(out[4 + i], e);
            }}
            out[8 + i] = fmax(out[8 + i], fabs(u[i]));
            if (!isfinite(e)) {{
                why = 3;
            }} else if (!(e <= limit[i])) {{
                why = 0;
            }} else if (!isfinite(u[i])) {{
                why = 1;
            }} else if (4 * k >= 3 * steps && e > e0[i] && e > limit[4 + i]) {{
                why = 2;
            }}
            if (why >= 0) {{
                out[15 + i] = (double)k;
                out[19 + i] = (double)why;
                out[23 + i] = why == 1 ? fabs(u[i]) : e;
                if (out[13] < 0.0) {{
                    out[13] = (double)k;
                    out[14] = (double)i;
                }}
                ++failed;
            }}
        }}
        if (failed == 4 || !finite) {{
            return;
        }}
        if (failed == 0) {{
            out[12] = fmin(out[12], u[0]);
        }}
        if (k < steps) {{
            plant(x, u, v, h * (double)k, h, xn);
            memcpy(x, xn, sizeof x);
            memcpy(s, sn, sizeof s);
        }}
    }}
}}
"""


@dataclass(frozen=True)
class Flight:
    """The outcome of one nominal flight."""

    max_error: tuple[float, ...]  # per channel, whole flight (until divergence)
    final_error: tuple[float, ...]  # per channel, over the last quarter
    max_command: tuple[float, ...]  # max |U1..U4|
    min_thrust: float  # min U1
    diverged_at: float | None  # s, or None: when the first channel failed
    diverged_channel: int | None
    # every failing channel: (channel, t (s), reason of FAILURE_REASONS, |e| or |U| there)
    failures: tuple[tuple[int, float, str, float], ...] = ()


def _source(program: Program, scenario: Scenario) -> str:
    f = program.function()
    ys = [ca.SX.sym(f"y[{i}]") for i in range(8)]
    rs = [ca.SX.sym(f"r[{i}]") for i in range(12)]
    ss = [ca.SX.sym(f"s[{i}]") for i in range(max(program.state_size(), 1))]
    ps = [ca.SX.sym(f"p[{i}]") for i in range(len(program.constants))]
    u, s_next = f(
        ca.vertcat(*ys), ca.vertcat(*rs), ca.vertcat(*ss[: program.state_size()]), ca.vertcat(*ps)
    )
    law_printer = Printer(real="double", precision="double", helper_prefix="law_", temp_prefix="a")
    law_lines = law_printer.assignments(
        [(f"u[{i}]", u[i], False) for i in range(4)]
        + [(f"s_next[{i}]", s_next[i], False) for i in range(program.state_size())]
    )

    x = ca.vertcat(*[ca.SX.sym(f"x[{i}]") for i in range(8)])
    U = ca.vertcat(*[ca.SX.sym(f"U[{i}]") for i in range(4)])
    t, h = ca.SX.sym("t"), ca.SX.sym("h")
    fields_sx = [ca.SX.sym(f"v[{i}]") for i in range(len(VEHICLE_FIELDS))]
    v = Vehicle(*fields_sx)  # type: ignore[arg-type]  # symbols where Vehicle declares floats
    Usat = rotor_saturation(v, U)
    dist = lambda tt: ca.vertcat(*scenario.disturbance(tt)[2:])  # noqa: E731 (dz, dphi, ...)
    xdot = lambda xx, tt: paper_xdot(v, xx, Usat, dist(tt))  # noqa: E731
    x_next = rk4_expr(xdot, x, t, h, 1)  # the step h is a symbol here
    plant_printer = Printer(
        real="double", precision="double", helper_prefix="plant_", temp_prefix="b"
    )
    plant_lines = plant_printer.assignments([(f"x_next[{i}]", x_next[i], False) for i in range(8)])
    y = paper_measurement(x)
    measure_lines = plant_printer.assignments([(f"y[{i}]", y[i], False) for i in range(8)])
    indent = lambda lines: "\n".join("    " + ln for ln in lines)  # noqa: E731
    helpers = list(dict.fromkeys(law_printer.helpers() + plant_printer.helpers()))
    return _TEMPLATE.format(
        helpers="\n\n".join(helpers),
        law=indent(law_lines),
        plant=indent(plant_lines),
        measure=indent(measure_lines),
        ns=max(program.state_size(), 1),
        nout=_OUT,
    )


def _cache_dir() -> Path:
    return Path(tempfile.gettempdir()) / f"asmcgen-nominal-{os.getuid()}"


_LOADED: dict[str, object] = {}


def _runner(source: str):
    """The compiled flight of this source, built once per machine and loaded once per process."""
    key = hashlib.sha256(source.encode()).hexdigest()[:20]
    if key in _LOADED:
        return _LOADED[key]
    work = _cache_dir()
    lib = work / f"libnominal-{key}.so"
    if not lib.is_file():
        work.mkdir(parents=True, exist_ok=True)
        own = Path(tempfile.mkdtemp(prefix=".build-", dir=work))
        try:
            (own / "nominal.c").write_text(source)
            cmd = [
                host_compiler(),
                C_STANDARD,
                "-O2",
                "-fPIC",
                "-shared",
                str(own / "nominal.c"),
                "-o",
                str(own / lib.name),
                "-lm",
            ]
            tools.run(cmd, what="compiling the nominal flight")
            os.replace(own / lib.name, lib)  # atomic: other processes never see half a file
        finally:
            shutil.rmtree(own, ignore_errors=True)
    ffi = cffi.FFI()
    ffi.cdef(_CDEF)
    handle = (ffi, ffi.dlopen(str(lib)))
    _LOADED[key] = handle
    return handle


_SOURCES: dict[tuple, str] = {}


def _structure_key(program: Program, scenario: Scenario) -> tuple:
    """What the printed flight depends on besides the constants' values: the law's statements
    (constants are symbols in them), its constants' names, and the scenario's disturbance."""
    t = ca.SX.sym("t")
    return (
        tuple(c.name for c in program.constants),
        program.state_size(),
        str(ca.vertcat(*scenario.disturbance(t))),
        tuple(
            (
                type(st).__name__,
                str(getattr(st, "lvalue", getattr(st, "sym", ""))),
                str(getattr(st, "expr", "")),
            )
            for st in program.statements
        ),
    )


_REFERENCES: dict[tuple, np.ndarray] = {}


def _reference(scenario: Scenario, sample_time: float) -> np.ndarray:
    """The scenario's reference at every sample, (steps + 1, 12), computed once per step."""
    key = (
        scenario.name,
        scenario.duration,
        sample_time,
        # the references of scenarios that share a name differ somewhere among these
        tuple(v for j in range(9) for v in scenario.reference(scenario.duration * j / 8.3)),
    )
    if key not in _REFERENCES:
        steps = int(round(scenario.duration / sample_time))
        _REFERENCES[key] = np.ascontiguousarray(
            [scenario.reference(k * sample_time) for k in range(steps + 1)], dtype=float
        )
    return _REFERENCES[key]


def fly(cfg: Config, program: Program, scenario: Scenario | None = None) -> Flight:
    """The nominal flight of `program` through `scenario` (default: the configuration's own, the
    paper's if it has none) at the configured step, on the paper's model with the nominal
    [vehicle]."""
    scenario = scenario or scenario_of(cfg)
    key = _structure_key(program, scenario)
    if key not in _SOURCES:
        _SOURCES[key] = _source(program, scenario)
    ffi, lib = _runner(_SOURCES[key])
    Ts = cfg.sample_time
    ref = _reference(scenario, Ts)
    steps = len(ref) - 1
    v = np.array([getattr(cfg.vehicle, f) for f in VEHICLE_FIELDS], dtype=float)
    p = np.ascontiguousarray(program.parameter_values(), dtype=float)
    s0 = np.ascontiguousarray(
        program.initial_state() if program.state_size() else [0.0], dtype=float
    )
    limit = np.array(DIVERGED + tuple(10 * b for b in scenario.bounds), dtype=float)
    out = np.zeros(_OUT)
    ptr = lambda a: ffi.cast("double *", a.ctypes.data)  # noqa: E731
    if p.size == 0:
        p = np.zeros(1)
    lib.fly(steps, Ts, ptr(v), ptr(p), ptr(s0), ptr(ref), ptr(limit), ptr(out))
    k = int(out[13])
    failures = tuple(
        (i, float(out[15 + i] * Ts), FAILURE_REASONS[int(out[19 + i])], float(out[23 + i]))
        for i in sorted(range(4), key=lambda i: (out[15 + i], i))
        if out[15 + i] >= 0
    )
    return Flight(
        tuple(out[0:4]),
        tuple(out[4:8]),
        tuple(out[8:12]),
        float(out[12]),
        None if k < 0 else k * Ts,
        None if k < 0 else int(out[14]),
        failures,
    )


def channel_keys(law: str, i: int) -> str:
    """The configuration keys that shape channel i's loop: what to change when it diverges."""
    if law == "asmc":
        return (
            f"asmc.gamma[{2 * i}], asmc.gamma[{2 * i + 1}], asmc.lambda[{i}], asmc.k[{i}], "
            f"asmc.c[{i}]"
        )
    if law == "lqr":
        return f"lqr.q_error[{i}], lqr.q_rate[{i}], lqr.q_integral[{i}], lqr.r[{i}]"
    return f"adrc.omega_c[{i}], adrc.omega_o[{i}]"


def _failed(where: str, fl: Flight, gains: dict[int, str]) -> str:
    """One sentence naming every failing channel: when, why and which keys shape its loop.
    "Diverges" only for what crosses DIVERGED or turns non-finite."""
    diverged, unsettled = [], []
    for i, t, why, value in fl.failures:
        a, u, lim = AXES[i], UNITS[i], DIVERGED[i]
        if why == "beyond":
            diverged.append(
                f"in {a} at t = {t:.4g} s (|e_{a}| = {_above(value, lim)} {u}, beyond {lim:g} {u})"
            )
        elif why == "nonfinite":
            diverged.append(f"in {a} at t = {t:.4g} s (e_{a} is not finite)")
        elif why == "command":
            diverged.append(f"in {a} at t = {t:.4g} s (U{i + 1} is not finite)")
        else:
            unsettled.append(
                f"in {a} (|e_{a}| = {value:.3g} {u} at t = {t:.4g} s, in the last quarter of the "
                f"flight: above its initial value and 10 times the scenario's bound)"
            )
    parts = []
    if diverged:
        parts.append("diverges " + _and(diverged))
    if unsettled:
        parts.append("does not settle " + _and(unsettled))
    failing = [i for i, *_ in fl.failures]
    shaped = (
        f"the loop is shaped by {gains[failing[0]]}"
        if len(failing) == 1
        else "the loops are shaped by " + "; ".join(f"{gains[i]} ({AXES[i]})" for i in failing)
    )
    return f"{where} {_and(parts)}, with the per-channel checks of k and c passed; {shaped}"


def _above(value: float, limit: float) -> str:
    """`value` with the fewest digits (at least 3) that still print it above `limit`."""
    for digits in range(3, 17):
        text = f"{value:.{digits}g}"
        if float(text) > limit:
            return text
    return repr(value)


def _and(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def findings(cfg: Config, program: Program, scenario: Scenario | None = None) -> list[Finding]:
    """The nominal flight's objections: an error if it diverges, warnings for commands the
    rotors cannot deliver."""
    scenario = scenario or scenario_of(cfg)
    gains = {i: channel_keys(cfg.law, i) for i in range(4)}
    fl = fly(cfg, program, scenario)
    out: list[Finding] = []
    where = (
        f"the nominal flight of scenario '{scenario.name}' at sample_time = "
        f"{cfg.sample_time:g} s (paper's model, nominal [vehicle]"
    )
    where += ", rotors saturated)" if cfg.vehicle.has_rotor_range else ")"
    if fl.failures:
        out.append(
            Finding(gains[fl.failures[0][0]].split(",")[0].strip(), _failed(where, fl, gains))
        )
        return out
    v = cfg.vehicle
    if v.has_rotor_range:
        lo, hi = 4 * v.thrust_min, 4 * v.thrust_max
        moment = 2 * (v.thrust_max - v.thrust_min)
        allowed = (hi, moment, moment, moment)
        for i, (peak, a) in enumerate(zip(fl.max_command, allowed)):
            if peak > a * (1 + 1e-9):
                out.append(
                    Finding(
                        "vehicle.thrust_max",
                        (
                            f"{where}: peak |U{i + 1}| = {peak:.4g} N exceeds the {a:.4g} N that "
                            f"four rotors of thrust_max = {v.thrust_max:g} N can deliver; the "
                            f"rotors saturate (set guards.u_min/u_max, or `asmcgen tune` the gains)"
                        ),
                        severity="warning",
                    )
                )
        if fl.min_thrust < lo - 1e-9 and lo > 0:
            out.append(
                Finding(
                    "vehicle.thrust_min",
                    (
                        f"{where}: U1 falls to {fl.min_thrust:.4g} N, below the {lo:.4g} N of four "
                        f"rotors at thrust_min"
                    ),
                    severity="warning",
                )
            )
    if fl.min_thrust < 0:
        out.append(
            Finding(
                "guards.u_min",
                (
                    f"{where}: U1 goes negative ({fl.min_thrust:.4g} N): rotors cannot pull "
                    f"(give vehicle.thrust_max or guards.u_min, or lower the altitude gains)"
                ),
                severity="warning",
            )
        )
    return out

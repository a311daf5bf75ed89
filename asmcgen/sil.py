"""Software-in-the-loop: the generated C against the Python reference of the same law.

(a) Per step, on random (measurement, reference, state) samples. In double the C must reproduce
    CasADi's evaluation to a relative error of 1e-12. In float the inputs are first rounded to
    float, and the error is measured in float ulps of each output's *terms' magnitude*: a running
    first-order rounding-error bound, computed by walking the same SX graph, that is what float
    arithmetic can promise (an output that cancels to near zero has large terms, and its float
    error scales with them, not with its value).
(b) In closed loop, the C and the Python controllers fly the same plant through the same scenario;
    their trajectories must agree to 1e-9 in double.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .codegen.operations import operation
from .config import Config
from .laws import LAWS
from .laws.base import COMMAND_FIELDS, REFERENCE_FIELDS, Program, ReferenceController
from .sim import AXES, Plant, Scenario, Trajectory, simulate

DOUBLE_REL_TOL = 1e-12
# Float ulps of the terms' magnitude. The deepest output of a step is about a dozen operations,
# each erring by at most half an ulp of what it adds up, and libm's float functions by about one:
# 16 ulps bounds that with margin, while a gain wrong by 1e-5 relative exceeds it.
FLOAT_ULP_TOL = 16.0
CLOSED_LOOP_TOL = {
    "double": 1e-9,
    # Float rounds every step and the estimates integrate 2e4 of them: the loop is
    # held to 1 mm / 1 mrad, and the scenario's tracking bounds must hold too.
    "float": 1e-3,
}
FLOAT_EPS = float(np.finfo(np.float32).eps)


def magnitude_function(f: ca.Function) -> ca.Function:
    """Inputs of `f` -> (M of every output, conditioned).

    M is the magnitude of the terms an output is made of: |a| + |b| for a sum, |a| M(b) + M(a) |b|
    for a product, and through a function its value plus the derivative times its argument's M
    (the first-order propagation of a relative perturbation of every input and intermediate);
    each operation's rule is in `codegen.operations`. A float evaluation of a depth-d graph errs
    by at most about d ulps of M. `conditioned` is 0 where a discontinuous operation (sign, a
    comparison) has its argument within 4 * FLOAT_ULP_TOL ulps of M of a jump, where no
    tolerance can hold."""
    ins = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    flat = ca.vertcat(*[ca.vec(x) for x in ins])
    offsets = np.cumsum([0] + [f.nnz_in(i) for i in range(f.n_in())])
    val: dict[int, ca.SX] = {}
    mag: dict[int, ca.SX] = {}
    # output -> element -> magnitude, each set by its OUTPUT instruction (none is left unset)
    outs_m: list[dict[int, ca.SX]] = [{} for _ in range(f.n_out())]
    conditioned = ca.SX(1)
    for k in range(f.n_instructions()):
        op, a, o = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_OUTPUT:  # output o = (which, element) reads work slot a
            (src,) = a
            which, element = o
            outs_m[which][element] = mag[src]
            continue
        (w,) = o  # every other instruction writes one work slot
        if op == ca.OP_INPUT:  # a = (which input, element)
            which, element = a
            v = flat[int(offsets[which] + element)]
            val[w], mag[w] = v, ca.fabs(v)
            continue
        if op == ca.OP_CONST:
            c = f.instruction_constant(k)
            val[w], mag[w] = ca.SX(c), ca.SX(abs(c))
            continue
        x, mx = val[a[0]], mag[a[0]]
        y, my = (val[a[1]], mag[a[1]]) if len(a) > 1 else (None, None)  # unary: one input
        # the operation's rounding rule, from the table the printer spells it from
        v, m, ok = operation(op).rounding(x, mx, y, my, 4 * FLOAT_ULP_TOL * FLOAT_EPS)
        conditioned = conditioned * ok
        val[w], mag[w] = v, m
    outs = [ca.vertcat(*[col[e] for e in range(f.nnz_out(i))]) for i, col in enumerate(outs_m)]
    return ca.Function("magnitude", ins, outs + [conditioned])


def random_samples(n: int, state_size: int, seed: int) -> tuple[np.ndarray, ...]:
    """Measurements, references and states spread over the flight envelope (|angles| < 1.3 rad,
    within Assumption 2), with estimates of either sign."""
    rng = np.random.default_rng(seed)
    y = np.empty((n, 8))
    y[:, 0] = rng.uniform(-10, 10, n)
    y[:, 1:4] = rng.uniform(-1.3, 1.3, (n, 3))
    y[:, 4:8] = rng.uniform(-5, 5, (n, 4))
    ref = np.empty((n, len(REFERENCE_FIELDS)))
    ref[:, :8] = y[:, :8] + rng.normal(0, 1, (n, 8))
    ref[:, 8:] = rng.uniform(-10, 10, (n, 4))
    x = rng.uniform(-5, 5, (n, state_size))
    return y, ref, x


@dataclass
class StepAgreement:
    samples: int
    excluded: int  # samples at a discontinuity of sign() (float only)
    max_rel_error: float  # double: max |c - ref| / |ref|
    max_ulps: float  # max |c - ref| / (eps * M), in ulps of the output's precision
    worst_output: str
    passed: bool


def step_agreement(program: Program, controller, n: int, seed: int) -> StepAgreement:
    """(a): one step of the C controller against the reference on `n` random samples."""
    f = program.function()
    y, ref, x = random_samples(n, program.state_size(), seed)
    is_float = controller.dtype == np.float32
    if is_float:  # compare arithmetic, not the rounding of the inputs
        y, ref, x = (a.astype(np.float32).astype(float) for a in (y, ref, x))
    p = program.parameter_values()
    u_ref, x_ref = (np.asarray(v).T for v in f.map(n)(y.T, ref.T, x.T, p))
    m_u, m_x, cond = (np.asarray(v).T for v in magnitude_function(f).map(n)(y.T, ref.T, x.T, p))
    out_ref = np.hstack([u_ref, x_ref])
    mag = np.hstack([m_u, m_x])
    out_c = np.empty_like(out_ref)
    for i in range(n):
        controller.set_state(x[i])
        out_c[i, :4] = controller.step(y[i], ref[i])
        out_c[i, 4:] = controller.state()
    err = np.abs(out_c - out_ref)
    keep = cond.ravel().astype(bool) if is_float else np.ones(n, bool)  # cond is 0 or 1
    eps = FLOAT_EPS if is_float else float(np.finfo(float).eps)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(err == 0, 0.0, err / np.abs(out_ref))
        ulps = np.where(err == 0, 0.0, err / (eps * mag))
    names = [f"u.{c}" for c in COMMAND_FIELDS] + [f"next {s}" for s in program.state_names()]
    measure = ulps if is_float else rel
    worst = int(np.argmax(measure[keep].max(axis=0)))
    max_rel, max_ulps = float(rel[keep].max()), float(ulps[keep].max())
    passed = bool(np.all(np.isfinite(out_c[keep]))) and (
        max_ulps <= FLOAT_ULP_TOL if is_float else max_rel <= DOUBLE_REL_TOL
    )
    return StepAgreement(n, int(n - keep.sum()), max_rel, max_ulps, names[worst], passed)


@dataclass
class LoopAgreement:
    """Each of the three measures is held to `tolerance`: the state absolutely (m, rad), the
    commands relative to max |U| of their channel, the estimates relative to their own scale
    (max |estimate| over the flight), since beta_hat1 is kilograms and delta_hat1 newtons."""

    steps: int
    max_state_error: float  # max |x_C - x_Python| over the trajectory
    max_command_error: float  # relative to max |U| of the channel
    max_estimate_error: float  # absolute, max |estimate_C - estimate_Python|
    tolerance: float
    passed: bool
    # No defaults: the one place that builds it, closed_loop_agreement, gives every verdict.
    max_estimate_rel_error: float  # relative to each estimate's max |value|
    state_passed: bool
    command_passed: bool
    estimate_passed: bool


def closed_loop_agreement(
    program: Program,
    controller,
    plant: Plant,
    scenario: Scenario,
    sample_time: float,
    tolerance: float,
    progress=None,
) -> tuple[LoopAgreement, Trajectory, Trajectory]:
    """(b): the C and the reference controller fly the same plant and scenario."""
    names = program.state_names()
    tc = simulate(controller, plant, scenario, sample_time, names, progress)
    tr = simulate(ReferenceController(program), plant, scenario, sample_time, names)
    scale_u = np.maximum(np.abs(tr.u).max(axis=0), 1e-300)
    dx = float(np.abs(tc.x - tr.x).max())
    du = float((np.abs(tc.u - tr.u) / scale_u).max())
    diff_e = np.abs(tc.estimates - tr.estimates)  # no columns for a law without estimates
    de = float(diff_e.max(initial=0.0))
    scale_e = np.abs(tr.estimates).max(axis=0, initial=0.0)
    # an estimate that stays at zero has no scale of its own: its error counts absolutely
    de_rel = float((diff_e / np.where(scale_e > 0, scale_e, 1.0)).max(initial=0.0))
    finite = bool(np.all(np.isfinite(tc.x)))
    ok_x, ok_u, ok_e = finite and dx <= tolerance, du <= tolerance, de_rel <= tolerance
    return (
        LoopAgreement(
            len(tc.t), dx, du, de, tolerance, ok_x and ok_u and ok_e, de_rel, ok_x, ok_u, ok_e
        ),
        tc,
        tr,
    )


@dataclass
class SilReport:
    """The verdict of `asmcgen sil`: (a) per step, (b) in closed loop, (c) the tracking of the
    generated C against the scenario's bounds, which only a law that claims them must meet."""

    name: str
    law: str
    precision: str
    sample_time: float
    source: str
    seed: int
    step: StepAgreement
    loop: LoopAgreement
    scenario: Scenario
    plant: str
    tracking_error: np.ndarray  # max |e| of z, phi, theta, psi in the scenario's window
    bounded: bool  # must the tracking meet the scenario's bounds?

    @property
    def tracking_passed(self) -> bool:
        return not self.bounded or bool(
            np.all(self.tracking_error <= np.asarray(self.scenario.bounds))
        )

    @property
    def passed(self) -> bool:
        return self.step.passed and self.loop.passed and self.tracking_passed

    def lines(self) -> list[str]:
        """The printed table."""
        a, loop, sc = self.step, self.loop, self.scenario
        mark = {True: "ok", False: "FAIL"}
        out = [
            f"SIL of {self.name} ({self.law}, {self.precision}, Ts = {self.sample_time} s) "
            f"from {self.source}",
            f"{'check':<48} {'measured':>12} {'limit':>12}  result",
        ]
        if self.precision == "double":
            out.append(
                f"{'(a) per step, max relative error':<48} {a.max_rel_error:12.3e} "
                f"{DOUBLE_REL_TOL:12.1e}  {mark[a.passed]}"
            )
        else:
            out.append(
                f"{'(a) per step, max error [ulps of terms]':<48} {a.max_ulps:12.3f} "
                f"{FLOAT_ULP_TOL:12.1f}  {mark[a.passed]}"
            )
        out.append(
            f"    {a.samples} random samples (seed {self.seed}); worst output "
            f"{a.worst_output}"
            + (f"; {a.excluded} at a sign() discontinuity left out" if a.excluded else "")
        )
        out += [
            f"{'(b) closed loop, max |x_C - x_Python|':<48} {loop.max_state_error:12.3e} "
            f"{loop.tolerance:12.1e}  {mark[loop.state_passed]}",
            f"{'    max |U_C - U_Python| / max |U|':<48} {loop.max_command_error:12.3e} "
            f"{loop.tolerance:12.1e}  {mark[loop.command_passed]}",
            f"{'    max |est_C - est_Python| / max |est|':<48} "
            f"{loop.max_estimate_rel_error:12.3e} {loop.tolerance:12.1e}  "
            f"{mark[loop.estimate_passed]}",
            f"    {loop.steps} steps of scenario '{sc.name}' on the {self.plant} plant",
        ]
        w = sc.window
        for axis, e, b in zip(AXES, self.tracking_error, sc.bounds):
            result = mark[bool(e <= b)] if self.bounded else "(reported)"
            out.append(
                f"{f'(c) C loop, max |e_{axis}| for t in [{w[0]:g}, {w[1]:g}] s':<48} "
                f"{e:12.3e} {b:12.1e}  {result}"
            )
        out.append("SIL passed" if self.passed else "SIL FAILED")
        return out


def run(
    cfg: Config,
    program: Program,
    controller,
    plant: Plant,
    scenario: Scenario,
    samples: int,
    seed: int,
    progress=None,
) -> SilReport:
    """(a), (b) and (c) of one compiled controller of `cfg`."""
    a = step_agreement(program, controller, n=samples, seed=seed)
    loop, tc, _ = closed_loop_agreement(
        program,
        controller,
        plant,
        scenario,
        cfg.sample_time,
        CLOSED_LOOP_TOL[cfg.precision],
        progress,
    )
    # The scenario's bounds are what the paper claims for ASMC; a baseline's tracking is
    # reported, not required (`asmcgen paper` compares the three).
    bounded = LAWS[cfg.law].meets_scenario_bounds
    return SilReport(
        cfg.name,
        cfg.law,
        cfg.precision,
        cfg.sample_time,
        cfg.source,
        seed,
        a,
        loop,
        scenario,
        plant.name,
        tc.max_tracking_error(scenario.window),
        bounded,
    )

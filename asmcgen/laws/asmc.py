"""The adaptive sliding mode control of Huang et al. (2021), eqs. (17)-(42).

Four decoupled channels (z, phi, theta, psi). Each has a sliding surface, a control law with
adaptive estimates of the lumped parameters beta1..beta8 and of the disturbance bounds
delta1..delta4, and adaptive laws for those estimates. The law never uses the true vehicle
parameters, only g.

Fixed-step semantics (a Simulink forward-Euler discrete integrator): the command at step k uses the
estimates held at step k; then every estimate advances by Ts times its adaptive law at step k.
"""

from __future__ import annotations

from typing import Self

import casadi as ca

from ..config import Config, Section, key, section
from ..errors import UserError
from .base import Finding, Law, Program, StateArray

TITLE = "Adaptive sliding mode control (Huang et al. 2021, eqs. 17-42)"

SWITCHINGS = ("sign", "sat", "tanh")


@section
class Params(Section):
    """[asmc]: Table 2, channel order z, phi, theta, psi, and the opt-in bounded adaptation."""

    c: tuple[float, ...] = key(
        "slopes c1..c4 of the sliding surfaces (17), (28), s3, s4", length=4, domain="positive"
    )
    k: tuple[float, ...] = key(
        "reaching gains k1..k4 of (18), (29), (39), (41)", length=4, domain="positive"
    )
    gamma: tuple[float, ...] = key(
        "learning gains gamma1..gamma8 of (19), (30), (40), (42)", length=8, domain="positive"
    )
    lambda_: tuple[float, ...] = key(
        "learning gains lambda1..lambda4 of the disturbance bounds",
        length=4,
        domain="positive",
        name="lambda",
    )
    switching: str = key(
        "sgn(s) of the paper, or the saturation of Remark 1, or tanh",
        choices=SWITCHINGS,
        default="sat",
    )
    boundary_layer: tuple[float, ...] = key(
        "boundary-layer widths Phi1..Phi4 of sat and tanh",
        length=4,
        domain="positive",
        default=(0.05,) * 4,
    )
    beta0: tuple[float, ...] = key(
        "initial estimates of beta1..beta8", length=8, default=(0.0,) * 8
    )
    delta0: tuple[float, ...] = key(
        "initial estimates of delta1..delta4", length=4, default=(0.0,) * 4
    )
    # Bounded adaptation, each off unless given (the paper's laws have none of them):
    beta_min: tuple[float, ...] = key(
        "projection of the estimates of beta1..beta8 onto [beta_min, beta_max]",
        length=8,
        default=(),
    )
    beta_max: tuple[float, ...] = key("upper ends of that projection", length=8, default=())
    delta_max: tuple[float, ...] = key(
        "projection of the estimates of delta1..delta4 onto [0, delta_max]",
        length=4,
        domain="positive",
        default=(),
    )
    dead_zone: tuple[float, ...] = key(
        "per channel: no adaptation while |s| is below this width",
        length=4,
        domain="nonnegative",
        default=(),
    )
    leakage: tuple[float, ...] = key(
        "per channel: sigma-modification, each estimate's rate loses sigma times the estimate",
        length=4,
        domain="nonnegative",
        default=(),
    )

    def validate(self, source: str, prefix: str) -> Self:
        """The projection bounds of beta: both ends together, each min below its max."""
        if bool(self.beta_min) != bool(self.beta_max):
            missing = "beta_max" if self.beta_min else "beta_min"
            raise UserError(
                f"{source}: {prefix}{missing}: missing; beta_min and beta_max come together"
            )
        for i, (lo, hi) in enumerate(zip(self.beta_min, self.beta_max)):
            if not lo < hi:
                raise UserError(
                    f"{source}: {prefix}beta_max[{i}]: {hi:g} is not above beta_min[{i}] = {lo:g}"
                )
        return self


# Per channel: the measured angle/altitude, its reference fields, which estimates it owns, and
# the product of rates that its cross-coupling term multiplies (eqs. 29, 39, 41).
CHANNELS = (
    # title, axis, beta indices, cross-coupling rates, (surface, control, adaptation) equations
    ("Altitude", "z", (0, 1), None, ("eq. (17)", "(18)", "(19)")),
    ("Roll", "phi", (2, 3), ("dtheta", "dpsi"), ("eq. (28)", "(29)", "(30)")),
    ("Pitch", "theta", (4, 5), ("dphi", "dpsi"), ("below eq. (42)", "(39)", "(40)")),
    ("Yaw", "psi", (6, 7), ("dphi", "dtheta"), ("below eq. (42)", "(41)", "(42)")),
)


def _switch(kind: str, s: ca.SX, phi: ca.SX | None) -> ca.SX:
    """sgn(s) with sgn(0) = 0, or its continuous replacements of Remark 1."""
    if kind == "sign":
        return ca.sign(s)
    assert phi is not None, "sat and tanh need a boundary layer"
    if kind == "sat":
        return ca.fmin(1, ca.fmax(-1, s / phi))
    return ca.tanh(s / phi)


Bound = tuple[float, float] | None


def _bounds(p: Params) -> tuple[list[Bound], list[Bound]]:
    """The projection bounds of the estimates (checked at load time by `Params.validate`)."""
    beta: list[Bound] = [*zip(p.beta_min, p.beta_max)] or [None for _ in p.beta0]
    delta: list[Bound] = [(0.0, hi) for hi in p.delta_max] or [None for _ in p.delta0]
    return beta, delta


def build(config: Config[Params]) -> Program:
    p = config.params
    Ts, switching = config.sample_time, p.switching
    beta_bounds, delta_bounds = _bounds(p)
    prog = Program(
        TITLE,
        [
            StateArray(
                "beta",
                tuple(f"beta{i}_hat" for i in range(1, 9)),
                tuple(p.beta0),
                "estimates of the lumped parameters beta1..beta8 (Sec. 3)",
            ),
            StateArray(
                "delta",
                tuple(f"delta{i}_hat" for i in range(1, 5)),
                tuple(p.delta0),
                "estimates of the disturbance bounds delta1..delta4 (Assumption 1)",
            ),
        ],
    )
    y, ref = prog.y, prog.ref
    beta, delta = prog.state["beta"], prog.state["delta"]

    g = prog.constant("g", config.vehicle.g, "m/s^2, gravity (Table 1)")
    dt = prog.constant("Ts", Ts, "s, sample time of the forward-Euler adaptation")
    c = [
        prog.constant(f"c{i + 1}", v, "sliding-surface slope (Table 2)") for i, v in enumerate(p.c)
    ]
    k = [prog.constant(f"k{i + 1}", v, "reaching gain (Table 2)") for i, v in enumerate(p.k)]
    gamma = [
        prog.constant(f"gamma{i + 1}", v, "learning gain of beta (Table 2)")
        for i, v in enumerate(p.gamma)
    ]
    lam = [
        prog.constant(f"lambda{i + 1}", v, "learning gain of delta (Table 2)")
        for i, v in enumerate(p.lambda_)
    ]
    Phi = [
        prog.constant(f"Phi{i + 1}", v, "boundary-layer width (Remark 1)")
        if switching != "sign"
        else None
        for i, v in enumerate(p.boundary_layer)
    ]
    switch_doc = {
        "sign": "sgn(s), sgn(0) = 0",
        "sat": "sat(s/Phi), Remark 1",
        "tanh": "tanh(s/Phi) for sgn(s), Remark 1",
    }[switching]

    tilt = prog.thrust_tilt(config.guards.cos_floor)
    for ch, (title, axis, (bi, bj), cross, (eq_s, eq_u, eq_adapt)) in enumerate(CHANNELS):
        n = ch + 1
        prog.section(
            f"{title} channel: sliding surface {eq_s}, control eq. {eq_u}, "
            f"adaptation eq. {eq_adapt}"
        )
        e = prog.let(f"e_{axis}", ref[axis] - y[axis], "tracking error (Sec. 2.2)")
        de = prog.let(f"de_{axis}", ref["d" + axis] - y["d" + axis], "its rate")
        # Eq. (17), (28); for pitch and yaw the paper's text below (42) prints phi and theta where
        # theta and psi are meant (a typo): s3 uses theta, s4 uses psi.
        s = prog.let(f"s{n}", c[ch] * e + de, f"sliding surface, {eq_s}")
        if axis == "z":
            # The regressor of beta1 in (18) and (19): c1 de_z + z_d'' + g.
            w = prog.let("w1", c[ch] * de + ref["ddz"] + g, "regressor of beta1 in (18), (19)")
            coupling = y["dz"]  # the regressor of beta2: the drag term kz z'
        else:
            assert cross is not None  # every attitude channel has its coupling rates
            w = prog.let(
                f"w{n}",
                c[ch] * de + ref["dd" + axis],
                f"regressor of beta{bi + 1} in {eq_u}, {eq_adapt}",
            )
            coupling = prog.let(
                f"r{n}", y[cross[0]] * y[cross[1]], f"regressor of beta{bj + 1}: the coupling rates"
            )
        sw = prog.let(f"sw{n}", _switch(switching, s, Phi[ch]), switch_doc)

        # The adaptive laws advance by forward Euler, x + Ts*x'. Each rate is written
        # gain*s*regressor so that Ts*gain is a product of constants the compiler folds.
        if axis == "z":
            # Eq. (18):
            # U1 = (b1 (c1 de_z + z_d'' + g) + b2 z' + d1 sgn(s1) + k1 s1)/(cos phi cos theta)
            prog.command(
                "U1",
                (beta[bi] * w + beta[bj] * coupling + delta[ch] * sw + k[ch] * s) / tilt,
                f"eq. {eq_u}",
            )
            # Eq. (19): beta2' = gamma2 s1 z'
            step_j = dt * gamma[bj] * s * coupling
        else:
            # Eqs. (29), (39), (41): U = d sgn(s) + k s + b_i (c de + x_d'') - b_j (rate product)
            prog.command(
                f"U{n}",
                delta[ch] * sw + k[ch] * s + beta[bi] * w - beta[bj] * coupling,
                f"eq. {eq_u}",
            )
            # Eqs. (30), (40), (42): beta_j' = -gamma_j s (rate product)
            step_j = -(dt * gamma[bj] * s * coupling)
        step_i = dt * gamma[bi] * s * w  # beta_i' = gamma_i s (regressor)
        step_d = dt * lam[ch] * ca.fabs(s)  # delta' = lambda |s|
        doc = f"forward Euler of eq. {eq_adapt}"
        bounded = _Bounded(prog, p, ch, n, s, dt)
        prog.update("beta", bi, bounded(beta[bi], step_i, beta_bounds[bi], f"beta{bi + 1}"), doc)
        prog.update("beta", bj, bounded(beta[bj], step_j, beta_bounds[bj], f"beta{bj + 1}"), doc)
        prog.update("delta", ch, bounded(delta[ch], step_d, delta_bounds[ch], f"delta{n}"), doc)
    prog.limit_commands(config.guards.limits)
    return prog


def nominal_betas(config: Config) -> tuple[tuple[str, float], ...]:
    """The lumped parameters that divide each channel's reaching gain (Sec. 3), from [vehicle]."""
    v = config.vehicle
    return (
        ("beta1 = m", v.m),
        ("beta3 = Jx/L", v.Jx / v.L),
        ("beta5 = Jy/L", v.Jy / v.L),
        ("beta7 = Jz/f", v.Jz / v.f),
    )


def check(config: Config[Params]) -> list[Finding]:
    """Discrete stability of each sampled channel at the configured step, with the nominal
    parameters of [vehicle]. On the sliding surface e' = -c e becomes e+ = (1 - Ts c) e, and off
    it the reaching law s' = -(k/beta) s becomes s+ = (1 - Ts k/beta) s: both factors must lie
    in (-1, 1)."""
    Ts, p = config.sample_time, config.params
    out = []
    for i, ((title, *_), (bname, beta)) in enumerate(zip(CHANNELS, nominal_betas(config))):
        k, c, n = p.k[i], p.c[i], i + 1
        if not Ts * k / beta < 2:
            factor = 1 - Ts * k / beta
            why = (
                f"{title.lower()} channel diverges at sample_time = {Ts:g} s: the sampled "
                f"sliding dynamics contract by 1 - Ts*k{n}/beta{2 * i + 1} = "
                f"1 - {Ts:g}*{k:g}/{beta:.4g} = {factor:.3g} per step (nominal {bname} from "
                f"[vehicle]), and |1 - Ts*k/beta| < 1 needs k[{i}] < {2 * beta / Ts:.4g} at "
                f"this step, or sample_time < {2 * beta / k:.4g} s with k[{i}] = {k:g}"
            )
            out.append(Finding(f"asmc.k[{i}]", why))
        if not Ts * c < 2:
            why = (
                f"{title.lower()} channel diverges at sample_time = {Ts:g} s: on the "
                f"sliding surface the error contracts by 1 - Ts*c{n} = {1 - Ts * c:.3g} per "
                f"step; it needs c[{i}] < {2 / Ts:.4g}, or sample_time < {2 / c:.4g} s"
            )
            out.append(Finding(f"asmc.c[{i}]", why))
    return out


class _Bounded:
    """The update of one estimate, x + Ts x', with the opt-in bounds of its channel: a dead zone
    (no adaptation while |s| < width), sigma-modification (x' loses sigma x) and projection
    onto [min, max]. With none of them it is exactly the paper's forward-Euler step."""

    def __init__(self, prog: Program, p: Params, ch: int, n: int, s: ca.SX, dt: ca.SX):
        self.prog, self.dt = prog, dt
        self.active = None
        if p.dead_zone:
            width = prog.constant(f"dead_zone{n}", p.dead_zone[ch], "adaptation dead zone")
            self.active = prog.let(
                f"adapting{n}", ca.fabs(s) >= width, "1 outside the dead zone, 0 inside"
            )
        self.sigma = (
            prog.constant(f"sigma{n}", p.leakage[ch], "sigma-modification") if p.leakage else None
        )

    def __call__(self, x: ca.SX, step: ca.SX, bounds: Bound, name: str) -> ca.SX:
        if self.active is not None:
            step = self.active * step
        if self.sigma is not None:
            step = step - self.dt * self.sigma * x
        new = x + step
        if bounds is not None:
            lo = self.prog.constant(f"{name}_min", bounds[0], "projection bound")
            hi = self.prog.constant(f"{name}_max", bounds[1], "projection bound")
            new = ca.fmin(hi, ca.fmax(lo, new))
        return new


# The paper's section 4.1 claims its tracking bounds for this law: `asmcgen sil` requires them.
LAW = Law("asmc", TITLE, Params, build, check, meets_scenario_bounds=True)

"""The paper's first baseline: linear quadratic regulation per channel (ref. [35] of Huang et al.
2021), designed at generate time on the hover linearization of eqs. (9), (15) (`hover`).

Discrete, not continuous, Riccati: the controller runs at a fixed step with its command held, so
the gains solve the discrete algebraic Riccati equation of the zero-order-hold sampled channel at
the configured `sample_time`. They are optimal for the loop that is actually flown and stay
stabilizing at any step; as the step shrinks they tend to the continuous gains.

Cost per channel, summed over steps and scaled by Ts so that it approximates the integral:
    q_integral xi^2 + q_error e^2 + q_rate e'^2 + r (b u)^2,
e = y_d - y, xi the running integral of e. `r` weighs the commanded acceleration b u rather than
the force, so that one set of weights suits any vehicle: with q_rate = 0 and no integral the
nominal closed loop is a Butterworth pair with bandwidth (q_error / r)^(1/4) rad/s.

Control: u = u_ff + Kp e + Kd e' + Ki xi, u_ff = inertia y_d'' + drag y_d' keeping the nominal
channel on its reference; for altitude U1 = (m g + u) / (cos phi cos theta), the tilt compensation
of eq. (18). Integral action is off by default (q_integral = 0), as in the plain state feedback of
[35]: the nominal model makes the steady state of a step exact and sin(t) has zero mean.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config, Section, key, section
from . import exactly, hover
from .base import COMMAND_FIELDS, Finding, Law, Program, StateArray

TITLE = "Discrete LQR per channel about hover (baseline [35] of Huang et al. 2021)"


@section
class Params(Section):
    """[lqr]: the weights of each channel's cost, z, phi, theta, psi (every key has a default)."""

    q_error: tuple[float, ...] = key(
        "weights of the tracking errors e_z, e_phi, e_theta, e_psi",
        length=4,
        domain="positive",
        default=(1.0, 256.0, 256.0, 256.0),
    )
    q_rate: tuple[float, ...] = key(
        "weights of their rates", length=4, domain="nonnegative", default=(0.0,) * 4
    )
    q_integral: tuple[float, ...] = key(
        "weights of their integrals; 0 leaves the channel without integral action",
        length=4,
        domain="nonnegative",
        default=(0.0,) * 4,
    )
    r: tuple[float, ...] = key(
        "weights of the commanded accelerations b*u",
        length=4,
        domain="positive",
        default=(1.0,) * 4,
    )


def bandwidth_weights(omega, integral: bool = False) -> dict[str, tuple[float, ...]]:
    """The weights that give each channel's nominal loop the bandwidth omega (rad/s, one per
    channel), the knob of the study's fronts. Without integral action q_error = omega^4 against
    r = 1, a Butterworth pair at omega: the symmetric root locus of the double integrator is
    Delta(s) Delta(-s) = s^4 + q_error / r. With it (the first-class variant for constant
    disturbances), q_integral = omega^6 and q_error = omega^4, so that Delta(s) Delta(-s) =
    -s^6 - omega^4 s^2 + omega^6: the same shape of poles at every omega, -0.83 omega and a
    pair of magnitude 1.10 omega with damping 0.60 (the roots of x^6 + x^2 - 1 = 0, x = s/omega,
    in the left half plane)."""
    w = np.asarray(omega, dtype=float)
    return {
        "q_error": tuple(w**4),
        "q_rate": (0.0,) * w.size,
        "q_integral": tuple(w**6) if integral else (0.0,) * w.size,
        "r": (1.0,) * w.size,
    }


@dataclass(frozen=True)
class Gains:
    kp: float
    kd: float
    ki: float  # 0 without integral action
    poles: tuple[complex, ...]  # of the nominal sampled closed loop, z-plane


def design(cfg: Config[Params]) -> tuple[Gains, ...]:
    """The DARE gains of every channel for the configured weights and sample time."""
    p, Ts = cfg.params, cfg.sample_time
    out = []
    for i, ch in enumerate(hover.channels(cfg.vehicle)):
        Ad, Bd = hover.zoh(ch, Ts)
        # State (y - y_d, y' - y_d'), and with integral action first the sum Ts*(y - y_d).
        weights = [p.q_error[i], p.q_rate[i]]
        if p.q_integral[i] > 0:
            A = np.zeros((3, 3))
            A[0, 0], A[0, 1], A[1:, 1:] = 1.0, Ts, Ad
            B = np.vstack([[0.0], Bd])
            weights = [p.q_integral[i]] + weights
        else:
            A, B = Ad, Bd
        Q = np.diag(weights) * Ts
        R = np.array([[p.r[i] * ch.b**2 * Ts]])
        # printed into the generated C: solved the same to the last bit on every machine
        A_, B_, R_ = exactly.matrix(A), exactly.matrix(B), exactly.matrix(R)
        P = exactly.solve_dare(A_, B_, exactly.matrix(Q), R_)
        K = np.array(exactly.flatten(exactly.lqr_gain(A_, B_, P, R_)), dtype=float)
        poles = tuple(complex(z) for z in np.linalg.eigvals(A - B @ K[None, :]))
        ki, kp, kd = K if K.size == 3 else np.r_[0.0, K]
        out.append(Gains(float(kp), float(kd), float(ki), poles))
    return tuple(out)


def build(config: Config[Params]) -> Program:
    Ts, v = config.sample_time, config.vehicle
    gains = design(config)
    prog = Program(
        TITLE,
        [
            StateArray(
                "xi",
                tuple(f"xi_{a}" for a in hover.AXES),
                (0.0,) * 4,
                "integrals of the tracking errors (zero where q_integral = 0)",
            ),
        ],
    )
    y, ref, xi = prog.y, prog.ref, prog.state["xi"]
    g = prog.constant("g", v.g, "m/s^2, gravity (Table 1)")
    dt = (
        prog.constant("Ts", Ts, "s, sample time of the integrators")
        if any(k.ki for k in gains)
        else None
    )
    tilt = prog.thrust_tilt(config.guards.cos_floor)
    for i, (ch, K) in enumerate(zip(hover.channels(v), gains)):
        axis, n = ch.axis, i + 1
        prog.section(f"{ch.title} channel: u = u_ff + Kp e + Kd e'" + (" + Ki xi" if K.ki else ""))
        how = f"DARE gain at Ts = {Ts:g} s"
        kp = prog.constant(f"Kp{n}", K.kp, f"{how}, on e_{axis}")
        kd = prog.constant(f"Kd{n}", K.kd, f"{how}, on de_{axis}")
        inertia = prog.constant(
            f"inertia{n}",
            ch.inertia,
            "1/b of the hover linearization" + (": m" if axis == "z" else ""),
        )
        e = prog.let(f"e_{axis}", ref[axis] - y[axis], "tracking error")
        de = prog.let(f"de_{axis}", ref["d" + axis] - y["d" + axis], "its rate")
        feedback = kp * e + kd * de
        if K.ki:
            ki = prog.constant(f"Ki{n}", K.ki, f"{how}, on the integral of e_{axis}")
            assert dt is not None  # declared above when any channel integrates
            feedback = feedback + ki * xi[i]
            prog.update("xi", i, xi[i] + dt * e, "forward Euler of xi' = e")
        ff = inertia * ref["dd" + axis]
        if ch.drag:
            drag = prog.constant(f"drag{n}", ch.drag, "N/(m/s), kz (Table 1)")
            ff = ff + drag * ref["d" + axis]
        u = prog.let(f"u_{axis}", ff + feedback, "feed-forward of the nominal channel + feedback")
        if axis == "z":
            prog.command(
                "U1",
                (inertia * g + u) / tilt,
                "hover thrust m g plus u, tilt-compensated as eq. (18)",
            )
        else:
            prog.command(COMMAND_FIELDS[i], u)
    prog.limit_commands(config.guards.limits)
    return prog


def check(config: Config[Params]) -> list[Finding]:
    """The Riccati gains stabilize the nominal sampled channel by construction; refuse anyway if
    rounding or a degenerate weight left a pole on or outside the unit circle."""
    out = []
    for i, (ch, g) in enumerate(zip(hover.channels(config.vehicle), design(config))):
        r = max(abs(z) for z in g.poles)
        if not r < 1:
            why = (
                f"{ch.title.lower()} channel: the sampled closed loop has a pole of "
                f"magnitude {r:.6g} at sample_time = {config.sample_time:g} s"
            )
            out.append(Finding(f"lqr.q_error[{i}]", why))
    return out


LAW = Law("lqr", TITLE, Params, build, check)

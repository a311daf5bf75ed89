"""The paper's second baseline: linear active disturbance rejection control per channel (ref.
[36] of Huang et al. 2021), with the bandwidth parameterization of Gao (2003).

Each channel is treated as y'' = f + b0 u, f the "total disturbance" (gravity, drag, coupling,
the unknown d) and b0 the nominal input gain of the hover linearization (`hover`): 1/m for
altitude with u = U1 cos(phi) cos(theta), L/Jx, L/Jy, f/Jz for the angles.

A third-order extended state observer estimates (y, y', f) from y alone. It is discretized as the
zero-order-hold *current* estimator of Miklosovic, Radke and Gao (2006): predict with the exact
sampled model and the input held over the last step, then correct with the measurement of this
step,
    x_pred = Phi x_prev + Gamma u_prev,    x = x_pred + Lc (y - x_pred1),
Phi = [1 T T^2/2; 0 1 T; 0 0 1], Gamma = b0 [T^2/2; T; 0], and Lc placing the three observer
poles at beta = exp(-omega_o T), the image of the continuous triple pole at -omega_o:
    Lc = [1 - beta^3, 3 (1 - beta)^2 (1 + beta) / (2 T), (1 - beta)^3 / T^2].
Being exact for the sampled model, it stays stable at any omega_o T, where forward Euler of the
continuous observer needs omega_o T small.

Control: u = (kp (y_d - x1) + kd (y_d' - x2) + y_d'' - x3) / b0, with kp = omega_c^2 and
kd = 2 omega_c (a critically damped pair at -omega_c), and U1 = u / (cos phi cos theta).
"""

from __future__ import annotations

import math

import numpy as np

from ..config import Config, Section, key, section
from . import hover
from .base import COMMAND_FIELDS, Finding, Law, Program, StateArray

TITLE = "Linear ADRC with a discrete extended state observer (baseline [36] of Huang et al. 2021)"

# Defaults: the -3 dB bandwidth of the nominal loop (a critically damped pair at omega_c has it at
# omega_c sqrt(sqrt(2) - 1)) equal to that of ASMC's sliding motion e' = -c e with Table 2's c,
# and the observer ten times faster.
BANDWIDTH_RATIO = math.sqrt(math.sqrt(2.0) - 1.0)
_DEFAULT_OMEGA_C = tuple(round(c / BANDWIDTH_RATIO, 3) for c in (1.0, 4.0, 4.0, 4.0))


@section
class Params(Section):
    """[adrc]: the bandwidths of each channel, z, phi, theta, psi (every key has a default)."""

    omega_c: tuple[float, ...] = key(
        "rad/s, controller bandwidths of z, phi, theta, psi",
        length=4,
        domain="positive",
        default=_DEFAULT_OMEGA_C,
    )
    omega_o: tuple[float, ...] = key(
        "rad/s, observer bandwidths",
        length=4,
        domain="positive",
        default=tuple(round(10 * w, 2) for w in _DEFAULT_OMEGA_C),
    )


def observer_gains(omega_o: float, T: float) -> tuple[float, float, float]:
    """Lc of the ZOH current estimator with its three poles at exp(-omega_o T)."""
    beta = math.exp(-omega_o * T)
    return (1.0 - beta**3, 1.5 * (1.0 - beta) ** 2 * (1.0 + beta) / T, (1.0 - beta) ** 3 / T**2)


def _per_axis(prefix: str) -> tuple[str, ...]:
    return tuple(f"{prefix}_{a}" for a in hover.AXES)


def build(config: Config[Params]) -> Program:
    p, T, v = config.params, config.sample_time, config.vehicle
    prog = Program(
        TITLE,
        [
            StateArray(
                "x1", _per_axis("x1"), (0.0,) * 4, "observer estimates of z, phi, theta, psi"
            ),
            StateArray("x2", _per_axis("x2"), (0.0,) * 4, "observer estimates of their rates"),
            StateArray(
                "x3", _per_axis("x3"), (0.0,) * 4, "observer estimates of the total disturbances f"
            ),
            StateArray(
                "u_last",
                _per_axis("u_last"),
                (0.0,) * 4,
                "inputs u of the last step: U1 cos(phi) cos(theta), U2, U3, U4",
            ),
        ],
    )
    y, ref, st = prog.y, prog.ref, prog.state
    dt = prog.constant("T", T, "s, sample time")
    half_t2 = prog.constant("T2_2", T * T / 2, "s^2, T^2/2 of the sampled model")
    tilt = prog.thrust_tilt(config.guards.cos_floor)
    for i, ch in enumerate(hover.channels(v)):
        axis, n = ch.axis, i + 1
        prog.section(f"{ch.title} channel: extended state observer, then the control law")
        wc, wo = p.omega_c[i], p.omega_o[i]
        b0 = prog.constant(f"b0_{n}", ch.b, "nominal input gain of the hover linearization")
        g1 = prog.constant(f"g1_{n}", ch.b * T * T / 2, "Gamma(1) = b0 T^2/2")
        g2 = prog.constant(f"g2_{n}", ch.b * T, "Gamma(2) = b0 T")
        l1, l2, l3 = (
            prog.constant(
                f"l{j + 1}_{n}", lj, f"observer gain Lc({j + 1}), poles at exp(-{wo:g} T)"
            )
            for j, lj in enumerate(observer_gains(wo, T))
        )
        kp = prog.constant(f"kp{n}", wc * wc, f"omega_c^2, omega_c = {wc:g} rad/s")
        kd = prog.constant(f"kd{n}", 2 * wc, "2 omega_c")
        x1, x2, x3, u_last = (st[a][i] for a in ("x1", "x2", "x3", "u_last"))
        p1 = prog.let(f"p1_{axis}", x1 + dt * x2 + half_t2 * x3 + g1 * u_last, "predicted output")
        p2 = prog.let(f"p2_{axis}", x2 + dt * x3 + g2 * u_last, "predicted rate")
        innov = prog.let(f"eo_{axis}", y[axis] - p1, "innovation")
        z1 = prog.let(f"z1_{axis}", p1 + l1 * innov, "corrected output estimate")
        z2 = prog.let(f"z2_{axis}", p2 + l2 * innov, "corrected rate estimate")
        z3 = prog.let(f"z3_{axis}", x3 + l3 * innov, "corrected total disturbance")
        u0 = prog.let(
            f"u0_{axis}",
            kp * (ref[axis] - z1) + kd * (ref["d" + axis] - z2) + ref["dd" + axis],
            "PD law on the estimates",
        )
        u = prog.let(f"u_{axis}", (u0 - z3) / b0, "cancel the total disturbance")
        if axis == "z":
            prog.command("U1", u / tilt, "u = U1 cos(phi) cos(theta)")
        else:
            prog.command(COMMAND_FIELDS[i], u)
        for name, value in (("x1", z1), ("x2", z2), ("x3", z3), ("u_last", u)):
            prog.update(name, i, value)
    prog.limit_commands(config.guards.limits)
    return prog


def closed_loop(ch: hover.Channel, omega_c: float, omega_o: float, T: float) -> np.ndarray:
    """The nominal sampled loop as one linear map on (y, y', x1, x2, x3 of the last step, u of
    the last step), reference zero: plant by zero-order hold, the current estimator, the law."""
    Ad, Bd = hover.zoh(ch, T)
    Phi = np.array([[1, T, T * T / 2], [0, 1, T], [0, 0, 1]])
    Gam = ch.b * np.array([T * T / 2, T, 0.0])
    Lc = np.array(observer_gains(omega_o, T))
    K = np.array([omega_c**2, 2 * omega_c, 1.0]) / ch.b
    # x_hat = (I - Lc C) (Phi x_hat_prev + Gam u_prev) + Lc y,  u = -K x_hat
    IL = np.eye(3) - np.outer(Lc, [1.0, 0.0, 0.0])
    est = np.zeros((3, 6))
    est[:, 0] = Lc
    est[:, 2:5] = IL @ Phi
    est[:, 5] = IL @ Gam
    u = -K @ est
    M = np.zeros((6, 6))
    M[0:2, 0:2] = Ad
    M[0:2, :] += np.outer(Bd.ravel(), u)
    M[2:5, :] = est
    M[5, :] = u
    return M


def check(config: Config[Params]) -> list[Finding]:
    """The spectral radius of each channel's nominal sampled loop must be below 1."""
    p, T, out = config.params, config.sample_time, []
    for i, ch in enumerate(hover.channels(config.vehicle)):
        wc, wo = p.omega_c[i], p.omega_o[i]
        r = max(abs(np.linalg.eigvals(closed_loop(ch, wc, wo, T))))
        if not r < 1:
            why = (
                f"{ch.title.lower()} channel diverges at sample_time = {T:g} s: its nominal "
                f"sampled loop (observer omega_o = {wo:g}, controller omega_c = {wc:g} "
                f"rad/s) has a pole of magnitude {r:.4g}; lower omega_c[{i}] or shorten "
                f"sample_time"
            )
            out.append(Finding(f"adrc.omega_c[{i}]", why))
    return out


LAW = Law("adrc", TITLE, Params, build, check)

"""Quadrotor dynamics in CasADi: the paper's control model and a rigid-body model.

`paper_model` is eqs. (9) (altitude row) and (15) with the rotor inertia neglected, as the paper
designs against: the reference plant of the software-in-the-loop checks.
State: z, dz, phi, dphi, theta, dtheta, psi, dpsi (the measurement order of the C API is
z, phi, theta, psi, dz, dphi, dtheta, dpsi; `paper_measurement` maps one to the other).

`rigid_body_model` is the full model the paper starts from: eq. (9) for the translation, eq. (13)
for the body rates with the gyroscopic torque of eq. (12), and the Euler-angle kinematics of
eq. (14). State: x, y, z, dx, dy, dz, phi, theta, psi, p, q, r.

Disturbances are accelerations (m/s^2, rad/s^2), as in eqs. (9) and (15).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .config import Vehicle

PAPER_STATES = ("z", "dz", "phi", "dphi", "theta", "dtheta", "psi", "dpsi")
RIGID_STATES = ("x", "y", "z", "dx", "dy", "dz", "phi", "theta", "psi", "p", "q", "r")

# Eq. (5) and the definitions below eq. (11): U = A F. A's rows are orthogonal with norm^2 4,
# so F = A^T U / 4.
ALLOCATION = np.array(
    [
        [1, 1, 1, 1],  # U1 = F1 + F2 + F3 + F4
        [1, -1, 1, -1],  # U2 = F1 + F3 - F2 - F4
        [-1, -1, 1, 1],  # U3 = F3 + F4 - F1 - F2
        [1, -1, -1, 1],
    ],  # U4 = F1 + F4 - F2 - F3
    dtype=float,
)


def paper_model(v: Vehicle) -> ca.Function:
    """(x[8], U[4], d[4]) -> dx/dt[8]: eq. (9), z row, and eq. (15) with Jr = 0."""
    x = ca.SX.sym("x", 8)
    U = ca.SX.sym("U", 4)
    d = ca.SX.sym("d", 4)
    return ca.Function(
        "paper_model", [x, U, d], [paper_xdot(v, x, U, d)], ["x", "U", "d"], ["xdot"]
    )


def paper_xdot(v: Vehicle, x: ca.SX, U: ca.SX, d: ca.SX) -> ca.SX:
    """The expression of `paper_model`; the vehicle's fields may be numbers or symbols."""
    _, dz, phi, dphi, theta, dtheta, _, dpsi = ca.vertsplit(x)
    ddz = (U[0] * ca.cos(phi) * ca.cos(theta) - v.kz * dz - v.m * v.g) / v.m + d[0]  # (9)
    ddphi = ((v.Jy - v.Jz) * dtheta * dpsi + v.L * U[1]) / v.Jx + d[1]  # (15)
    ddtheta = ((v.Jz - v.Jx) * dphi * dpsi + v.L * U[2]) / v.Jy + d[2]  # (15)
    ddpsi = ((v.Jx - v.Jy) * dphi * dtheta + v.f * U[3]) / v.Jz + d[3]  # (15)
    return ca.vertcat(dz, ddz, dphi, ddphi, dtheta, ddtheta, dpsi, ddpsi)


def paper_measurement(x: ca.SX | np.ndarray):
    """The C API's measurement (z, phi, theta, psi, dz, dphi, dtheta, dpsi) of a paper state."""
    return x[[0, 2, 4, 6, 1, 3, 5, 7]]


def euler_rates_matrix(phi, theta):
    """Eq. (14): [dphi, dtheta, dpsi] = W(phi, theta) [p, q, r]."""
    sp, cp, tt, ct = ca.sin(phi), ca.cos(phi), ca.tan(theta), ca.cos(theta)
    return ca.vertcat(
        ca.horzcat(1, sp * tt, cp * tt), ca.horzcat(0, cp, -sp), ca.horzcat(0, sp / ct, cp / ct)
    )


def rotor_speeds(v: Vehicle, U: ca.SX) -> ca.SX:
    """Rotor speeds from the inputs: F = A^-1 U, F_i = kf Omega_i^2 (thrust only, F_i >= 0)."""
    F = ca.mtimes(ca.DM(ALLOCATION.T / 4.0), U)
    return ca.sqrt(ca.fmax(F, 0) / v.kf)


def rotor_saturation(v: Vehicle, U):
    """U as the rotors deliver it: each rotor's share F = A^-1 U clamped to
    [thrust_min, thrust_max], then U = A F (eq. 5). Unchanged when thrust_max is infinite (no
    rotor range given); the vehicle's fields may be numbers or symbols (then the range is
    switched at run time, and an infinite thrust_max passes U through exactly)."""
    if isinstance(v.thrust_max, (int, float)) and v.thrust_max == float("inf"):
        return U
    A = ca.DM(ALLOCATION)
    F = ca.mtimes(ca.DM(ALLOCATION.T / 4.0), U)
    delivered = ca.mtimes(A, ca.fmin(v.thrust_max, ca.fmax(v.thrust_min, F)))
    if isinstance(v.thrust_max, (int, float)):
        return delivered
    on = v.thrust_max < 1e300
    return U + on * (delivered - U)


def rigid_body_model(v: Vehicle) -> ca.Function:
    """(x[12], U[4], d[6]) -> dx/dt[12]: eqs. (9), (12)-(14), with the rotor inertia Jr."""
    x = ca.SX.sym("x", 12)
    U = ca.SX.sym("U", 4)
    d = ca.SX.sym("d", 6)
    return ca.Function(
        "rigid_body_model", [x, U, d], [rigid_body_xdot(v, x, U, d)], ["x", "U", "d"], ["xdot"]
    )


def rigid_body_xdot(v: Vehicle, x: ca.SX, U: ca.SX, d: ca.SX) -> ca.SX:
    """The expression of `rigid_body_model`; the vehicle's fields may be numbers or symbols."""
    vel = x[3:6]
    phi, theta, psi = x[6], x[7], x[8]
    p, q, r = x[9], x[10], x[11]
    sp, cp, st, ct, ss, cs = (
        ca.sin(phi),
        ca.cos(phi),
        ca.sin(theta),
        ca.cos(theta),
        ca.sin(psi),
        ca.cos(psi),
    )
    acc = ca.vertcat(  # (9)
        (U[0] * (st * cp * cs + sp * ss) - v.kx * vel[0]) / v.m + d[0],
        (U[0] * (st * cp * ss - sp * cs) - v.ky * vel[1]) / v.m + d[1],
        (U[0] * cp * ct - v.kz * vel[2] - v.m * v.g) / v.m + d[2],
    )
    Om = rotor_speeds(v, U)
    Om11 = Om[1] + Om[2] - Om[0] - Om[3]  # (12)
    body = ca.vertcat(  # (13)
        ((v.Jy - v.Jz) * q * r - v.Jr * q * Om11 + v.L * U[1]) / v.Jx + d[3],
        ((v.Jz - v.Jx) * p * r + v.Jr * p * Om11 + v.L * U[2]) / v.Jy + d[4],
        ((v.Jx - v.Jy) * p * q + v.f * U[3]) / v.Jz + d[5],
    )
    euler = ca.mtimes(euler_rates_matrix(phi, theta), x[9:12])  # (14)
    return ca.vertcat(vel, acc, euler, body)


def rigid_body_measurement(x: ca.SX) -> ca.SX:
    """The C API's measurement of a rigid-body state: Euler-angle rates through eq. (14)."""
    rates = ca.mtimes(euler_rates_matrix(x[6], x[7]), x[9:12])
    return ca.vertcat(x[2], x[6], x[7], x[8], x[5], rates)


def rk4_step(f: ca.Function, disturbance: ca.Function, h: float, substeps: int = 1) -> ca.Function:
    """(x, U, t) -> x(t + h): classical Runge-Kutta with U held, the disturbance evaluated at the
    stage times. `disturbance` maps t to the model's disturbance vector."""
    x0 = ca.SX.sym("x", f.size1_in(0))
    U = ca.SX.sym("U", f.size1_in(1))
    t0 = ca.SX.sym("t")
    x = rk4_expr(lambda x, t: f(x, U, disturbance(t)), x0, t0, h, substeps)
    return ca.Function("rk4", [x0, U, t0], [x], ["x", "U", "t"], ["x_next"])


def rk4_expr(xdot, x0: ca.SX, t0: ca.SX, h: float | ca.SX, substeps: int = 1) -> ca.SX:
    """x(t0 + h) by classical Runge-Kutta with `substeps` steps; xdot(x, t) is the right side."""
    dt = h / substeps
    x, t = x0, t0
    for _ in range(substeps):
        k1 = xdot(x, t)
        k2 = xdot(x + dt / 2 * k1, t + dt / 2)
        k3 = xdot(x + dt / 2 * k2, t + dt / 2)
        k4 = xdot(x + dt * k3, t + dt)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t = t + dt
    return x

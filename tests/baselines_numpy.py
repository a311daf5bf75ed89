"""Independent numpy transcriptions of the LQR and ADRC baselines, for the tests.

Written from the textbook formulas, sharing no code with asmcgen: the sampled model in closed form,
the discrete Riccati equation solved by iterating its recursion, the ESO as matrices.
Vectorized over samples (rows) where it matters.
"""

import math

import numpy as np

from paper_numpy import tilt


def channel_models(v):
    """(a, b) of y'' = -a y' + b u per channel: eq. (9) z row and eq. (15) about hover."""
    return [(v.kz / v.m, 1 / v.m), (0.0, v.L / v.Jx), (0.0, v.L / v.Jy), (0.0, v.f / v.Jz)]


def sampled(a, b, T):
    """Zero-order-hold sampling of (y, y') in closed form."""
    if a == 0:
        return np.array([[1, T], [0, 1]]), b * np.array([[T * T / 2], [T]])
    # (1 - e^-aT)/a and (T - (1 - e^-aT)/a)/a as their power series, free of cancellation
    s1 = sum((-a) ** (k - 1) * T**k / math.factorial(k) for k in range(1, 25))
    s2 = sum((-a) ** (k - 2) * T**k / math.factorial(k) for k in range(2, 25))
    return np.array([[1, s1], [0, math.exp(-a * T)]]), b * np.array([[s2], [s1]])


def riccati_by_iteration(A, B, Q, R, tol=1e-13, max_iter=2_000_000):
    """The stationary gain of the Riccati recursion P <- Q + A'PA - A'PB (R + B'PB)^-1 B'PA."""
    P = Q.copy()
    for _ in range(max_iter):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        Pn = Q + A.T @ P @ (A - B @ K)
        if np.max(np.abs(Pn - P)) <= tol * np.max(np.abs(Pn)):
            return K.ravel()
        P = Pn
    raise AssertionError("Riccati recursion did not converge")


def lqr_gains(p, v, T):
    """[(kp, kd, ki)] per channel for the [lqr] section p; cost scaled by T, r on b*u."""
    out = []
    for i, (a, b) in enumerate(channel_models(v)):
        Ad, Bd = sampled(a, b, T)
        if p.q_integral[i] > 0:
            A = np.block([[np.ones((1, 1)), np.array([[T, 0.0]])], [np.zeros((2, 1)), Ad]])
            B = np.vstack([[0.0], Bd])
            Q = np.diag([p.q_integral[i], p.q_error[i], p.q_rate[i]]) * T
        else:
            A, B = Ad, Bd
            Q = np.diag([p.q_error[i], p.q_rate[i]]) * T
        R = np.array([[p.r[i] * b * b * T]])
        K = riccati_by_iteration(A, B, Q, R)
        ki, kp, kd = K if K.size == 3 else (0.0, *K)
        out.append((kp, kd, ki))
    return out


AXES = ("z", "phi", "theta", "psi")


def lqr_step(gains, v, T, y, ref, xi, cos_floor=0.0):
    """U (n, 4) and the next integrals (n, 4). y: (n, 8), ref: (n, 12) as in the C API."""
    U, xi_next = np.empty((len(y), 4)), xi.copy()
    for i, ((kp, kd, ki), (a, b)) in enumerate(zip(gains, channel_models(v))):
        e, de = ref[:, i] - y[:, i], ref[:, 4 + i] - y[:, 4 + i]
        u = (ref[:, 8 + i] + a * ref[:, 4 + i]) / b + kp * e + kd * de + ki * xi[:, i]
        if i == 0:
            u = (v.m * v.g + u) / tilt(y[:, 1], y[:, 2], cos_floor)
        U[:, i] = u
        if ki:
            xi_next[:, i] = xi[:, i] + T * e
    return U, xi_next


def eso_matrices(b0, wo, T):
    """Phi, Gamma and the current-estimator gain Lc placing every pole at exp(-wo T)."""
    Phi = np.array([[1, T, T * T / 2], [0, 1, T], [0, 0, 1]])
    Gam = b0 * np.array([T * T / 2, T, 0])
    # Ackermann for the current estimator: the poles of (I - Lc C) Phi = Phi - Lc C Phi.
    beta = math.exp(-wo * T)
    C = np.array([[1.0, 0, 0]])
    O = np.vstack([C @ Phi, C @ Phi @ Phi, C @ Phi @ Phi @ Phi])
    charpoly = np.poly([beta] * 3)
    pPhi = sum(c * np.linalg.matrix_power(Phi, 3 - k) for k, c in enumerate(charpoly))
    Lc = pPhi @ np.linalg.solve(O, np.array([0, 0, 1.0]))
    return Phi, Gam, Lc


def adrc_step(p, v, T, y, ref, x1, x2, x3, u_last, cos_floor=0.0):
    """U (n, 4) and the next (x1, x2, x3, u_last), each (n, 4)."""
    n = len(y)
    U = np.empty((n, 4))
    nxt = [np.empty((n, 4)) for _ in range(4)]
    for i, (_, b0) in enumerate(channel_models(v)):
        Phi, Gam, Lc = eso_matrices(b0, p.omega_o[i], T)
        X = np.stack([x1[:, i], x2[:, i], x3[:, i]], axis=1)
        pred = X @ Phi.T + np.outer(u_last[:, i], Gam)
        Xc = pred + np.outer(y[:, i] - pred[:, 0], Lc)
        wc = p.omega_c[i]
        u = (
            wc * wc * (ref[:, i] - Xc[:, 0])
            + 2 * wc * (ref[:, 4 + i] - Xc[:, 1])
            + ref[:, 8 + i]
            - Xc[:, 2]
        ) / b0
        U[:, i] = u / tilt(y[:, 1], y[:, 2], cos_floor) if i == 0 else u
        for j in range(3):
            nxt[j][:, i] = Xc[:, j]
        nxt[3][:, i] = u
    return U, nxt

"""An independent numpy transcription of the paper's law, eqs. (17)-(42), for the tests.

Written from the paper and its reading notes, sharing no code with asmcgen, so that a slip in the
symbolic law cannot pass unseen. Vectorized over samples (rows).
"""

import numpy as np


def sgn(s):
    return np.sign(s)  # numpy's sign(0) is 0, as the law needs


def switch(kind, s, Phi):
    if kind == "sign":
        return sgn(s)
    if kind == "sat":
        return np.minimum(1.0, np.maximum(-1.0, s / Phi))
    return np.tanh(s / Phi)


def tilt(phi, theta, floor=0.0):
    """cos(phi) cos(theta), kept at or above `floor` in magnitude (the generated guard)."""
    c = np.cos(phi) * np.cos(theta)
    return np.copysign(np.maximum(np.abs(c), floor), c) if floor > 0 else c


def asmc_step(p, g, Ts, y, ref, beta, delta, cos_floor=0.0):
    """One fixed step. y: (n, 8) z, phi, theta, psi, dz, dphi, dtheta, dpsi; ref: (n, 12) the same
    plus ddz, ddphi, ddtheta, ddpsi; beta: (n, 8); delta: (n, 4). Returns U (n, 4) and the next
    beta, delta: the command uses the estimates held now, then each advances by Ts * its law."""
    c, k, gam, lam = p.c, p.k, p.gamma, p.lambda_
    Phi, kind = p.boundary_layer, p.switching
    z, phi, theta, psi, dz, dphi, dtheta, dpsi = y.T
    zd, phid, thetad, psid, dzd, dphid, dthetad, dpsid, ddzd, ddphid, ddthetad, ddpsid = ref.T
    b1, b2, b3, b4, b5, b6, b7, b8 = beta.T
    d1, d2, d3, d4 = delta.T

    # Altitude, eqs. (17)-(19)
    ez, dez = zd - z, dzd - dz
    s1 = c[0] * ez + dez
    U1 = (
        b1 * (c[0] * dez + ddzd + g) + b2 * dz + d1 * switch(kind, s1, Phi[0]) + k[0] * s1
    ) / tilt(phi, theta, cos_floor)
    db1 = gam[0] * s1 * (c[0] * dez + ddzd + g)
    db2 = gam[1] * s1 * dz
    dd1 = lam[0] * np.abs(s1)

    # Roll, eqs. (28)-(30)
    ephi, dephi = phid - phi, dphid - dphi
    s2 = c[1] * ephi + dephi
    U2 = (
        d2 * switch(kind, s2, Phi[1])
        + k[1] * s2
        + b3 * (c[1] * dephi + ddphid)
        - b4 * dtheta * dpsi
    )
    db3 = gam[2] * s2 * (c[1] * dephi + ddphid)
    db4 = -gam[3] * s2 * dtheta * dpsi
    dd2 = lam[1] * np.abs(s2)

    # Pitch, eqs. (39), (40); s3 = c3 e_theta + de_theta (the paper's text prints phi: a typo)
    eth, deth = thetad - theta, dthetad - dtheta
    s3 = c[2] * eth + deth
    U3 = (
        d3 * switch(kind, s3, Phi[2]) + k[2] * s3 + b5 * (c[2] * deth + ddthetad) - b6 * dphi * dpsi
    )
    db5 = gam[4] * s3 * (c[2] * deth + ddthetad)
    db6 = -gam[5] * s3 * dphi * dpsi
    dd3 = lam[2] * np.abs(s3)

    # Yaw, eqs. (41), (42); s4 = c4 e_psi + de_psi (the paper's text prints theta: a typo)
    eps_, deps = psid - psi, dpsid - dpsi
    s4 = c[3] * eps_ + deps
    U4 = (
        d4 * switch(kind, s4, Phi[3]) + k[3] * s4 + b7 * (c[3] * deps + ddpsid) - b8 * dphi * dtheta
    )
    db7 = gam[6] * s4 * (c[3] * deps + ddpsid)
    db8 = -gam[7] * s4 * dphi * dtheta
    dd4 = lam[3] * np.abs(s4)

    U = np.stack([U1, U2, U3, U4], axis=1)
    beta_next = beta + Ts * np.stack([db1, db2, db3, db4, db5, db6, db7, db8], axis=1)
    delta_next = delta + Ts * np.stack([dd1, dd2, dd3, dd4], axis=1)
    return U, beta_next, delta_next


def paper_plant_rhs(v, x, U, d):
    """Eqs. (9) (z row) and (15) with Jr = 0. x: z, dz, phi, dphi, theta, dtheta, psi, dpsi."""
    z, dz, phi, dphi, theta, dtheta, psi, dpsi = x
    ddz = (U[0] * np.cos(phi) * np.cos(theta) - v["kz"] * dz - v["m"] * v["g"]) / v["m"] + d[0]
    ddphi = ((v["Jy"] - v["Jz"]) * dtheta * dpsi + v["L"] * U[1]) / v["Jx"] + d[1]
    ddtheta = ((v["Jz"] - v["Jx"]) * dphi * dpsi + v["L"] * U[2]) / v["Jy"] + d[2]
    ddpsi = ((v["Jx"] - v["Jy"]) * dphi * dtheta + v["f"] * U[3]) / v["Jz"] + d[3]
    return np.array([dz, ddz, dphi, ddphi, dtheta, ddtheta, dpsi, ddpsi])

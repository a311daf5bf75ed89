"""The four channels of the paper's control model, eqs. (9) and (15), linearized about hover:
the plant the linear baselines (LQR, ADRC) are designed on.

About hover (phi = theta = 0, every rate zero) each channel is a damped double integrator

    y'' = -a y' + b u + d

  z:      u = U1 cos(phi) cos(theta) - m g,  a = kz/m,  b = 1/m      (eq. 9, z row)
  phi:    u = U2,                            a = 0,     b = L/Jx     (eq. 15)
  theta:  u = U3,                            a = 0,     b = L/Jy     (eq. 15)
  psi:    u = U4,                            a = 0,     b = f/Jz     (eq. 15)

The cross-coupling terms of eq. (15), e.g. (Jy - Jz) theta' psi' / Jx, are products of rates and
vanish to first order. Only the nominal [vehicle] values enter: the baselines know the vehicle,
the ASMC law does not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Vehicle
from . import exactly

AXES = ("z", "phi", "theta", "psi")
TITLES = ("Altitude", "Roll", "Pitch", "Yaw")


@dataclass(frozen=True)
class Channel:
    axis: str
    title: str
    a: float  # 1/s, velocity damping
    b: float  # input gain: 1/kg for z, 1/(kg m) for the angles (moment arm over inertia)
    inertia: float  # 1/b: m, Jx/L, Jy/L, Jz/f
    drag: float  # a/b: kz for z, 0 for the angles


def channels(v: Vehicle) -> tuple[Channel, ...]:
    pairs = ((v.kz / v.m, 1.0 / v.m), (0.0, v.L / v.Jx), (0.0, v.L / v.Jy), (0.0, v.f / v.Jz))
    return tuple(
        Channel(axis, title, a, b, 1.0 / b, a / b)
        for axis, title, (a, b) in zip(AXES, TITLES, pairs)
    )


def continuous(ch: Channel) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the state (y, y')."""
    return np.array([[0.0, 1.0], [0.0, -ch.a]]), np.array([[0.0], [ch.b]])


def zoh(ch: Channel, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """(Ad, Bd) of the channel sampled with the input held over each step (zero-order hold):
    exp([A B; 0 0] Ts), the same to the last bit on every machine (`exactly`). Bd is linear in
    b, so the exponential is taken with b = 1 and Bd scaled after: a large b (a light airframe's
    L/Jx) would otherwise set the exponential's scaling and cost it digits."""
    A, _ = continuous(ch)
    M = np.zeros((3, 3))
    M[:2, :2], M[1, 2] = A * Ts, Ts
    E = np.array(exactly.expm(exactly.matrix(M)))
    return E[:2, :2], E[:2, 2:] * ch.b

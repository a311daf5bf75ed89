"""Reference generators: what a scenario asks each channel z, phi, theta, psi to follow.

Per channel i the reference is a sum of four parts, with its first two derivatives (the laws
read x_d, dx_d and ddx_d: the surfaces and equivalent controls of eqs. 26-27, 30-31):

    x_d(t) = step + ramp t + amplitude sin(frequency t) + w(t)

where w(t) passes through the waypoints (t_j, w_j) with a quintic rest-to-rest blend
between consecutive ones (`blend`): the position, speed and acceleration are continuous, speed
and acceleration are zero at every waypoint, and a move of D in T seconds peaks at 1.875 D/T
in speed and 5.77 D/T^2 in acceleration. A raw step would ask the law for an infinite
acceleration; the blend asks for what the move's length and duration imply. Before the first
waypoint w holds the first row, after the last the last row.

The batch loop in C (`templates/batch.c.j2`, `NAME_batch_reference`) evaluates the same
generator from `packed()`, operation for operation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .laws.base import REFERENCE_FIELDS

ZERO4 = (0.0, 0.0, 0.0, 0.0)
# packed(): step, ramp, amplitude, frequency (4 each), the number of waypoints, then their rows
PACKED_HEAD = 17
WAYPOINT_WIDTH = 5  # t, z, phi, theta, psi


def blend(s: float) -> tuple[float, float, float]:
    """The quintic 10 s^3 - 15 s^4 + 6 s^5 on s in [0, 1], its first and second derivatives in
    s: from 0 to 1 with zero slope and curvature at both ends (the minimum-jerk move)."""
    s2 = s * s
    return (
        s2 * s * (10.0 - 15.0 * s + 6.0 * s2),
        s2 * (30.0 - 60.0 * s + 30.0 * s2),
        s * (60.0 - 180.0 * s + 120.0 * s2),
    )


@dataclass(frozen=True)
class Generator:
    """A scenario's reference, callable: t -> the 12 reference fields (x_d, dx_d, ddx_d of z,
    phi, theta, psi)."""

    step: tuple[float, ...] = ZERO4
    ramp: tuple[float, ...] = ZERO4
    amplitude: tuple[float, ...] = ZERO4
    frequency: tuple[float, ...] = ZERO4
    waypoints: tuple[tuple[float, ...], ...] = ()  # rows (t, z, phi, theta, psi), t increasing

    def __call__(self, t: float) -> np.ndarray:
        ref = np.zeros(len(REFERENCE_FIELDS))
        for i in range(4):
            a, w = self.amplitude[i], self.frequency[i]
            s, c = math.sin(w * t), math.cos(w * t)  # libm's, as the C calls
            ref[i] = self.step[i] + self.ramp[i] * t + a * s
            ref[4 + i] = self.ramp[i] + a * w * c
            ref[8 + i] = -a * (w * w) * s
        if self.waypoints:
            ref += self._waypoints(t)
        return ref

    def _waypoints(self, t: float) -> np.ndarray:
        out = np.zeros(len(REFERENCE_FIELDS))
        rows = self.waypoints
        j = 0
        while j + 1 < len(rows) and t >= rows[j + 1][0]:
            j += 1
        if j + 1 == len(rows) or t <= rows[0][0]:  # before the first, after the last: held
            out[:4] = rows[j][1:]
            return out
        t0, t1 = rows[j][0], rows[j + 1][0]
        T = t1 - t0
        b, db, ddb = blend((t - t0) / T)
        for i in range(4):
            d = rows[j + 1][1 + i] - rows[j][1 + i]
            out[i] = rows[j][1 + i] + d * b
            out[4 + i] = d * db / T
            out[8 + i] = d * ddb / (T * T)
        return out

    def is_constant(self) -> bool:
        return not (any(self.ramp) or any(self.amplitude) or len(self.waypoints) > 1)

    def packed(self) -> np.ndarray:
        """The generator's numbers as the batch loop in C reads them."""
        rows = [v for row in self.waypoints for v in row]
        return np.array(
            [*self.step, *self.ramp, *self.amplitude, *self.frequency, len(self.waypoints), *rows],
            dtype=float,
        )

    @staticmethod
    def constant(ref) -> Generator:
        """The generator of a constant reference: 12 fields whose derivatives are zero."""
        ref = np.asarray(ref, dtype=float).ravel()
        if ref.shape != (len(REFERENCE_FIELDS),) or np.any(ref[4:] != 0):
            raise ValueError(
                "a constant reference is 12 fields with zero derivatives; for anything else "
                "give a reference.Generator"
            )
        return Generator(step=tuple(float(x) for x in ref[:4]))

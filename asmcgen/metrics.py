"""Time-domain figures of merit of a sampled step response and of a command signal.

Pure numpy on sampled arrays; times between samples are found by linear interpolation, so that the
figures do not jump by a whole sample as a response moves.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

SETTLING_BAND = 0.02  # of the step size


@dataclass(frozen=True)
class StepMetrics:
    rise_time: float  # s, from 10 % to 90 % of the step; nan if never reached
    settling_time: float  # s, from the start until |y - r| stays within 2 % of the step; nan if
    # it is outside at the end
    overshoot: float  # %, of the step size; 0 if y never passes r
    steady_state_error: float  # max |r - y| over the steady-state window
    iae: float  # integral of |e| dt
    ise: float  # integral of e^2 dt
    itae: float  # integral of t |e| dt

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class CommandMetrics:
    max_abs: float  # max |u|
    total_variation: float  # sum |u[k+1] - u[k]| over the run
    chattering: float  # the same sum over the steady-state window only, where the step's
    # transient does not mask the switching

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _trapezoid(f: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum((f[1:] + f[:-1]) * np.diff(t)) / 2)


def _first_crossing(t: np.ndarray, f: np.ndarray, level: float) -> float:
    """The first time f reaches `level` from below, interpolated; nan if it never does."""
    above = np.nonzero(f >= level)[0]
    if above.size == 0:
        return math.nan
    k = int(above[0])
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (level - f[k - 1]) / (f[k] - f[k - 1]) * (t[k] - t[k - 1]))


def step_metrics(
    t: np.ndarray, y: np.ndarray, r: float, window: tuple[float, float], y0: float | None = None
) -> StepMetrics:
    """Figures of the response y(t) to a step from y0 (default y[0]) to r at t[0]."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    y0 = float(y[0]) if y0 is None else float(y0)
    size = r - y0
    if size == 0:
        raise ValueError("a step of size zero has no rise or settling time")
    x = (y - y0) / size  # the normalized response, 0 -> 1
    rise = _first_crossing(t, x, 0.9) - _first_crossing(t, x, 0.1)
    out = np.abs(x - 1) > SETTLING_BAND
    if out[-1]:
        settling = math.nan
    elif not out.any():
        settling = float(t[0])
    else:
        k = int(np.nonzero(out)[0][-1])  # the last sample outside the band; k + 1 is inside
        d0, d1 = abs(x[k] - 1) - SETTLING_BAND, abs(x[k + 1] - 1) - SETTLING_BAND
        settling = float(t[k] + d0 / (d0 - d1) * (t[k + 1] - t[k]))
    settling -= float(t[0])
    e = r - y
    in_window = (t >= window[0] - 1e-12) & (t <= window[1] + 1e-12)
    return StepMetrics(
        rise_time=rise,
        settling_time=settling,
        overshoot=max(0.0, float(x.max()) - 1.0) * 100.0,
        steady_state_error=float(np.abs(e[in_window]).max()),
        iae=_trapezoid(np.abs(e), t),
        ise=_trapezoid(e * e, t),
        itae=_trapezoid((t - t[0]) * np.abs(e), t),
    )


def command_metrics(t: np.ndarray, u: np.ndarray, window: tuple[float, float]) -> CommandMetrics:
    t, u = np.asarray(t, float), np.asarray(u, float)
    in_window = (t >= window[0] - 1e-12) & (t <= window[1] + 1e-12)
    return CommandMetrics(
        max_abs=float(np.abs(u).max()),
        total_variation=float(np.abs(np.diff(u)).sum()),
        chattering=float(np.abs(np.diff(u[in_window])).sum()),
    )

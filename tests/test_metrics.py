"""The metric functions against responses whose figures are known in closed form."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from asmcgen.metrics import command_metrics, step_metrics

DT = 1e-3


def test_first_order_response():
    tau, T = 0.7, 10.0
    t = np.arange(0, T + DT / 2, DT)
    y = 3.0 * (1 - np.exp(-t / tau))  # a step of 3 from 0
    m = step_metrics(t, y, 3.0, window=(8.0, 10.0))
    assert m.rise_time == pytest.approx(tau * math.log(9), rel=1e-5)
    assert m.settling_time == pytest.approx(tau * math.log(50), rel=1e-5)
    assert m.overshoot == 0.0
    assert m.steady_state_error == pytest.approx(3.0 * math.exp(-8.0 / tau), rel=1e-9)
    a = T / tau
    assert m.iae == pytest.approx(3 * tau * (1 - math.exp(-a)), rel=1e-6)
    assert m.ise == pytest.approx(9 * tau / 2 * (1 - math.exp(-2 * a)), rel=1e-6)
    assert m.itae == pytest.approx(3 * tau**2 * (1 - math.exp(-a) * (1 + a)), rel=1e-6)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7071])
def test_second_order_response(zeta):
    wn = 3.0
    wd = wn * math.sqrt(1 - zeta**2)

    def y(t):
        return 1 - np.exp(-zeta * wn * t) * (
            np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)
        )

    t = np.arange(0, 20 + DT / 2, DT)
    m = step_metrics(t, y(t), 1.0, window=(15.0, 20.0))
    assert m.overshoot == pytest.approx(
        100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), rel=1e-5
    )
    # Rise and settling times by root finding on the analytic response.
    tp = math.pi / wd  # the first peak
    t10 = brentq(lambda s: y(s) - 0.1, 0, tp)
    t90 = brentq(lambda s: y(s) - 0.9, 0, tp)
    assert m.rise_time == pytest.approx(t90 - t10, rel=1e-5)
    # the last time |y - 1| = 0.02: scan finely for the last sign change, then refine
    fine = np.linspace(0, 20, 200_001)
    g = np.abs(y(fine) - 1) - 0.02
    k = np.nonzero(np.diff(np.sign(g)))[0][-1]
    ts = brentq(lambda s: abs(y(s) - 1) - 0.02, fine[k], fine[k + 1])
    assert m.settling_time == pytest.approx(ts, rel=1e-4)


def test_a_response_that_never_settles_or_rises():
    t = np.arange(0, 10, DT)
    m = step_metrics(t, 1 + 0.5 * np.sin(t), 1.0, window=(5, 10), y0=0.0)
    assert math.isnan(m.settling_time)
    assert m.overshoot == pytest.approx(50.0, rel=1e-6)
    slow = step_metrics(t, 0.5 * (1 - np.exp(-t)), 1.0, window=(5, 10))
    assert math.isnan(slow.rise_time)
    with pytest.raises(ValueError):
        step_metrics(t, np.zeros_like(t), 0.0, window=(5, 10))


def test_negative_steps_are_measured_like_positive_ones():
    t = np.arange(0, 10 + DT / 2, DT)
    up = step_metrics(t, 1 - np.exp(-t), 1.0, window=(5, 10))
    down = step_metrics(t, np.exp(-t) - 1, -1.0, window=(5, 10))
    assert up == down


def test_command_figures_of_a_sinusoid():
    t = np.linspace(0, 4 * math.pi, 12_001)  # the peaks of sin(2 t) fall on samples
    w, A = 2.0, 1.5  # four periods over 4 pi
    m = command_metrics(t, A * np.sin(w * t), window=(0.0, 2 * math.pi))
    assert m.max_abs == pytest.approx(A, rel=1e-15)
    assert m.total_variation == pytest.approx(4 * A * 4, rel=1e-12)
    assert m.chattering == pytest.approx(4 * A * 2, rel=1e-12)  # the first two periods only

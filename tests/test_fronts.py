"""The fronts of the fair comparison: the noise the batch loop draws is the one recorded, the knobs
mean what they say, and the shipped baselines are the matched points: they hold the paper
scenario and spend ASMC's effort."""

import math

import numpy as np
import pytest

from asmcgen import config as cfgmod
from asmcgen import fronts, laws
from asmcgen.laws import lqr
from asmcgen.laws.adrc import BANDWIDTH_RATIO
from asmcgen.sim import SCENARIOS

from conftest import make_config

WINDOW = SCENARIOS["paper"].window


@pytest.fixture(scope="module")
def flyer(tmp_path_factory):
    return fronts.Flyer(tmp_path_factory.mktemp("fronts"), "paper", seed=7)


@pytest.fixture(scope="module")
def asmc_point(flyer):
    return fronts.evaluate(flyer, "asmc", 1.0, laws.load_config())


def test_the_recorded_noise_is_what_the_controller_read(flyer):
    """LQR without integral action is affine in the measurement: U2 = Kp (phi_d - phi_m) +
    Kd (0 - dphi_m). Recomputed from the recorded noisy measurement it must equal the command
    the C loop applied, which proves the numpy replica draws the C loop's noise."""
    cfg = make_config(law="lqr", name="lqr")
    tr = flyer.fly(cfg, "sin", noisy=True)
    g = lqr.design(cfg)[1]
    meas = tr.y_measured
    u2 = g.kp * (0.5 - meas[:, 1]) + g.kd * (0.0 - meas[:, 5])
    np.testing.assert_allclose(tr.u[:, 1], u2, rtol=0, atol=1e-9 * np.abs(tr.u[:, 1]).max())
    noise = meas - tr.y
    sigma = np.array([fronts.NOISE_SIGMA[f] for f in laws.base.MEASUREMENT_FIELDS])
    np.testing.assert_allclose(noise.std(axis=0), sigma, rtol=0.03)
    assert np.abs(noise.mean(axis=0) / sigma).max() < 0.05


def _lists(weights):
    return {k: [float(x) for x in v] for k, v in weights.items()}


def test_integral_weights_place_the_documented_poles():
    """q_integral = w^6, q_error = w^4, r = 1: the continuous-time roots of x^6 + x^2 - 1 (x =
    s / w) in the left half plane, here from the discrete design at a step where w Ts is small."""
    roots = np.roots([1, 0, 0, 0, 1, 0, -1])
    expected = np.sort(np.abs(roots[roots.real < 0]))
    w = np.array([2.0, 5.0, 5.0, 5.0])
    cfg = make_config(law="lqr", name="lqr", lqr=_lists(lqr.bandwidth_weights(w, integral=True)))
    for wi, g in zip(w, lqr.design(cfg)):
        s = np.log(np.array(g.poles)) / cfg.sample_time
        np.testing.assert_allclose(np.sort(np.abs(s)) / wi, expected, rtol=2e-2)
    pd = make_config(law="lqr", name="lqr", lqr=_lists(lqr.bandwidth_weights(w)))
    for wi, g in zip(w, lqr.design(pd)):  # a Butterworth pair at w
        s = np.log(np.array(g.poles)) / pd.sample_time
        np.testing.assert_allclose(np.abs(s) / wi, 1.0, rtol=1e-2)
        np.testing.assert_allclose(np.abs(np.angle(s)), 3 * math.pi / 4, rtol=1e-2)


def test_asmc_k_is_swept_only_where_the_sampled_loop_is_stable():
    base = laws.load_config()
    Ts, k, v = base.sample_time, base.params.k, base.vehicle
    betas = (v.m, v.Jx / v.L, v.Jy / v.L, v.Jz / v.f)  # the nominal betas of the reaching law
    limit = min(2 * b / (Ts * ki) for b, ki in zip(betas, k))
    assert fronts.asmc_k_limit(base) == pytest.approx(limit)
    knob = fronts.KNOBS["asmc_k"]
    for quick in (True, False):
        assert knob.scales(base, quick).max() < limit
    assert not laws.check(knob.config(base, 0.999 * limit))
    assert laws.check(knob.config(base, 1.001 * limit))


def test_interpolation_finds_a_power_law_and_says_when_it_cannot():
    pts = [
        fronts.Point(
            "lqr",
            (s,) * 4,
            True,
            (s**-2,) * 4,
            (0.0,) * 4,
            (10 * s**3,) * 4,
            (0.0,) * 4,
            (0.0,) * 4,
        )
        for s in (1.0, 10.0, 100.0)
    ]
    scale, reached = fronts._interpolate(pts, "tv", 0, 10 * 30.0**3)
    assert reached and scale == pytest.approx(30.0)
    scale, reached = fronts._interpolate(pts, "tv", 0, 1e12)
    assert not reached and scale == 100.0


@pytest.mark.parametrize("name", ["lqr", "adrc", "lqr_integral"])
def test_shipped_baselines_hold_the_paper_scenario_at_asmcs_effort(flyer, asmc_point, name):
    """The shipped baselines are the matched-effort points: within 0.1 m and 0.1 rad for t in
    [10, 20] s on the paper plant, and the total variation of each command under noise within
    10 % of ASMC's at the paper's gains (same noise sequence)."""
    cfg = laws.load_config(cfgmod.shipped_config_path(name))
    p = fronts.evaluate(flyer, name, 1.0, cfg)
    assert p.stable
    assert max(p.max_e) < 0.1, p.max_e
    ratio = np.asarray(p.tv) / np.asarray(asmc_point.tv)
    assert np.all(np.abs(ratio - 1) < 0.10), ratio


def test_shipped_bandwidth_variants_are_the_old_rule():
    c = np.asarray(laws.load_config().params.c, dtype=float)
    l = laws.load_config(cfgmod.shipped_config_path("lqr_bandwidth"))
    np.testing.assert_allclose(l.params.q_error, c**4)
    np.testing.assert_allclose(l.params.r, 1.0)
    assert not any(l.params.q_rate) and not any(l.params.q_integral)
    a = laws.load_config(cfgmod.shipped_config_path("adrc_bandwidth"))
    np.testing.assert_allclose(np.asarray(a.params.omega_c) * BANDWIDTH_RATIO, c, rtol=1e-3)
    np.testing.assert_allclose(a.params.omega_o, 10 * np.asarray(a.params.omega_c), rtol=1e-3)
    for cfg in (l, a):
        assert cfg.vehicle == laws.load_config().vehicle

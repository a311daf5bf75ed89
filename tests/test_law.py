"""The symbolic ASMC law against the paper: an independent numpy transcription, and the fixed-step
semantics the issue asks for."""

import casadi as ca
import numpy as np
import pytest

from asmcgen import laws
from asmcgen.laws.base import ReferenceController
from asmcgen.sil import random_samples

from conftest import make_config
from paper_numpy import asmc_step


def _evaluate(program, y, ref, x):
    f = program.function().map(len(y))
    u, xn = f(y.T, ref.T, x.T, program.parameter_values())
    return np.asarray(u).T, np.asarray(xn).T


@pytest.mark.parametrize("switching", ["sign", "sat", "tanh"])
def test_symbolic_law_matches_independent_transcription(switching):
    cfg = make_config(**{"asmc.switching": switching})
    program = laws.build(cfg)
    y, ref, x = random_samples(5000, 12, seed=7)
    u, xn = _evaluate(program, y, ref, x)
    U, beta, delta = asmc_step(
        cfg.params, cfg.vehicle.g, cfg.sample_time, y, ref, x[:, :8], x[:, 8:], cfg.guards.cos_floor
    )
    np.testing.assert_allclose(u, U, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(xn, np.hstack([beta, delta]), rtol=1e-12, atol=1e-12)


def test_pitch_and_yaw_surfaces_use_their_own_angles():
    """The paper's text defines s3, s4 with phi and theta (a typo): a pitch error must move U3 and
    not U4, a yaw error U4 and not U3."""
    cfg = make_config()
    ctrl = ReferenceController(laws.build(cfg))
    y = np.zeros(8)
    base = ctrl.step(y, np.zeros(12))
    for field, moved in ((2, 2), (3, 3)):  # theta_d -> U3, psi_d -> U4
        ctrl.initialize()
        ref = np.zeros(12)
        ref[field] = 0.1
        u = ctrl.step(y, ref)
        changed = np.nonzero(np.abs(u - base) > 0)[0].tolist()
        assert changed == [moved], (field, u)


def test_sign_of_zero_is_zero_and_saturation_definition():
    s = ca.SX.sym("s")
    from asmcgen.laws.asmc import _switch

    sign = ca.Function("f", [s], [_switch("sign", s, None)])
    sat = ca.Function("f", [s], [_switch("sat", s, 0.05)])
    tanh = ca.Function("f", [s], [_switch("tanh", s, 0.05)])
    assert float(sign(0.0)) == 0.0 and float(sign(-3.0)) == -1.0 and float(sign(1e-300)) == 1.0
    for v in (-1.0, -0.05, -0.01, 0.0, 0.02, 0.05, 7.0):
        assert float(sat(v)) == min(1.0, max(-1.0, v / 0.05))
        assert float(tanh(v)) == pytest.approx(np.tanh(v / 0.05), rel=1e-15)


def test_fixed_step_semantics():
    """Step k's command uses the estimates held at step k; then each estimate advances by
    Ts times its adaptive law evaluated at step k (forward Euler, as Simulink's discrete
    integrator)."""
    cfg = make_config(
        **{
            "asmc.beta0": [2.0, 0.01, 0.4, 0.1, 0.4, 0.2, 6.0, 0.1],
            "asmc.delta0": [0.5, 0.1, 0.1, 0.2],
        }
    )
    ctrl = ReferenceController(laws.build(cfg))
    rng = np.random.default_rng(3)
    y1, y2 = rng.normal(size=8) * 0.3, rng.normal(size=8) * 0.3
    ref = np.r_[8.0, 0.5, 0.5, 0.5, np.zeros(8)]
    x0 = ctrl.state()
    u1 = ctrl.step(y1, ref)
    x1 = ctrl.state()
    U, b, d = asmc_step(
        cfg.params, cfg.vehicle.g, cfg.sample_time, y1[None], ref[None], x0[None, :8], x0[None, 8:]
    )
    np.testing.assert_allclose(u1, U[0], rtol=1e-13)  # command from the held estimates
    np.testing.assert_allclose(x1, np.r_[b[0], d[0]], rtol=1e-13)
    u2 = ctrl.step(y2, ref)  # next command from x1, not x0
    U2, _, _ = asmc_step(
        cfg.params, cfg.vehicle.g, cfg.sample_time, y2[None], ref[None], x1[None, :8], x1[None, 8:]
    )
    np.testing.assert_allclose(u2, U2[0], rtol=1e-13)


def test_law_never_uses_the_true_vehicle_parameters():
    """Only g reaches the law: changing every other Table 1 value changes nothing."""
    a = laws.build(make_config())
    b = laws.build(
        make_config(
            **{
                "vehicle.m": 5.0,
                "vehicle.Jx": 1.0,
                "vehicle.kz": 0.5,
                "vehicle.L": 0.2,
                "vehicle.f": 0.1,
            }
        )
    )
    y, ref, x = random_samples(200, 12, seed=2)
    ua, xa = _evaluate(a, y, ref, x)
    ub, xb = _evaluate(b, y, ref, x)
    assert np.array_equal(ua, ub) and np.array_equal(xa, xb)
    c = laws.build(make_config(**{"vehicle.g": 9.81}))
    uc, _ = _evaluate(c, y, ref, x)
    assert not np.array_equal(ua[:, 0], uc[:, 0])


def test_only_asmc_is_held_to_the_scenario_bounds():
    """README: `sil`, `simulate` and `pil` require the scenario's bounds of ASMC, whose bounds
    the paper's section 4.1 claims; a baseline's tracking (LQR, ADRC) is only reported."""
    held = {name for name, law in laws.LAWS.items() if law.meets_scenario_bounds}
    assert held == {"asmc"}
    assert {"lqr", "adrc"} <= set(laws.LAWS)


def test_the_gain_constants_are_numbered_as_table_2():
    """The generated constants c1..c4, k1..k4, gamma1..gamma8, lambda1..lambda4 and Phi1..Phi4
    hold the configured Table 2 values, numbered as the paper numbers them (from 1)."""
    cfg = make_config()
    p = cfg.params
    values = {c.name: c.value for c in laws.build(cfg).constants}
    for symbol, given in (
        ("c", p.c),
        ("k", p.k),
        ("gamma", p.gamma),
        ("lambda", p.lambda_),
        ("Phi", p.boundary_layer),
    ):
        assert [values[f"{symbol}{n}"] for n in range(1, len(given) + 1)] == list(given), symbol
        assert f"{symbol}0" not in values, symbol

"""The LQR and ADRC baselines: their design against independent solutions, the symbolic laws
against independent transcriptions, and their generated C against the reference."""

import math
import re

import numpy as np
import pytest

from asmcgen import laws, pipeline
from asmcgen.errors import UserError
from asmcgen.laws import adrc, hover, lqr
from asmcgen.sil import (
    CLOSED_LOOP_TOL,
    DOUBLE_REL_TOL,
    FLOAT_ULP_TOL,
    closed_loop_agreement,
    random_samples,
    step_agreement,
)
from asmcgen.sim import SCENARIOS, make_plant

from baselines_numpy import adrc_step, channel_models, eso_matrices, lqr_gains, lqr_step, sampled
from conftest import DEFAULT_TOML, make_config, run_cli

INTEGRAL = {"law": "lqr", "lqr.q_integral": [0.5, 20, 20, 20], "lqr.q_rate": [0.1, 1, 1, 2]}


# The laws that are compared against ASMC rather than held to the paper's claims.
BASELINES = [n for n, law in laws.LAWS.items() if not law.meets_scenario_bounds]


def _evaluate(program, y, ref, x):
    f = program.function().map(len(y))
    u, xn = f(y.T, ref.T, x.T, program.parameter_values())
    return np.asarray(u).T, np.asarray(xn).T


def test_sampled_channel_is_the_exact_zero_order_hold():
    for ch in hover.channels(make_config().vehicle):
        Ad, Bd = hover.zoh(ch, 0.01)
        Ad2, Bd2 = sampled(ch.a, ch.b, 0.01)
        np.testing.assert_allclose(Ad, Ad2, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(Bd, Bd2, rtol=1e-10, atol=1e-18)


@pytest.mark.parametrize(
    "changes", [{"law": "lqr"}, INTEGRAL, {"law": "lqr", "sample_time": 0.005}]
)
def test_lqr_gains_agree_with_an_independent_riccati_solution(changes):
    cfg = make_config(**changes)
    ours = lqr.design(cfg)
    theirs = lqr_gains(cfg.params, cfg.vehicle, cfg.sample_time)
    for g, (kp, kd, ki) in zip(ours, theirs):
        np.testing.assert_allclose([g.kp, g.kd, g.ki], [kp, kd, ki], rtol=1e-7)
        assert all(abs(z) < 1 for z in g.poles)  # the sampled nominal loop is stable


def test_lqr_default_is_a_butterworth_pair_at_the_sliding_surface_slopes():
    """q_error = c^4, r = 1 on b u: the continuous LQR of y'' = b u has the gains
    [omega^2, sqrt(2) omega] / b with omega = c; the discrete gains approach them as Ts -> 0."""
    cfg = make_config(law="lqr", sample_time=1e-5)
    c = make_config().params.c
    for g, ch, ci in zip(lqr.design(cfg), hover.channels(cfg.vehicle), c):
        assert g.kp == pytest.approx(ci**2 / ch.b, rel=2e-3)
        # kd absorbs the drag a/b of the altitude channel
        assert g.kd == pytest.approx((math.sqrt(2) * ci - ch.a) / ch.b, rel=2e-3)
        s = np.log(np.array(g.poles)) / cfg.sample_time
        np.testing.assert_allclose(np.abs(s), ci, rtol=2e-3)
        np.testing.assert_allclose(-s.real / np.abs(s), 1 / math.sqrt(2), rtol=2e-3)


@pytest.mark.parametrize("changes", [{"law": "lqr"}, INTEGRAL])
def test_lqr_law_matches_independent_transcription(changes):
    cfg = make_config(**changes)
    program = laws.build(cfg)
    y, ref, x = random_samples(3000, program.state_size(), seed=5)
    u, xn = _evaluate(program, y, ref, x)
    # The gains are checked against the Riccati recursion above; here the law's structure.
    gains = [(g.kp, g.kd, g.ki) for g in lqr.design(cfg)]
    U, xi = lqr_step(gains, cfg.vehicle, cfg.sample_time, y, ref, x, cfg.guards.cos_floor)
    np.testing.assert_allclose(u, U, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(xn, xi, rtol=1e-12, atol=1e-15)


def test_observer_gains_place_every_pole_at_exp_minus_omega_o_T():
    for wo, T in ((15.54, 1e-3), (62.15, 1e-3), (300.0, 5e-3)):
        Phi, _, Lc = eso_matrices(1.0, wo, T)
        np.testing.assert_allclose(adrc.observer_gains(wo, T), Lc, rtol=1e-9)
        poles = np.linalg.eigvals((np.eye(3) - np.outer(Lc, [1, 0, 0])) @ Phi)
        # a triple root is found to about the cube root of the rounding error
        np.testing.assert_allclose(poles, math.exp(-wo * T), atol=2e-5)


def test_adrc_law_matches_independent_transcription():
    cfg = make_config(law="adrc")
    program = laws.build(cfg)
    y, ref, x = random_samples(3000, program.state_size(), seed=6)
    u, xn = _evaluate(program, y, ref, x)
    parts = [x[:, 4 * j : 4 * j + 4] for j in range(4)]
    U, nxt = adrc_step(
        cfg.params, cfg.vehicle, cfg.sample_time, y, ref, *parts, cos_floor=cfg.guards.cos_floor
    )
    np.testing.assert_allclose(u, U, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(xn, np.hstack(nxt), rtol=1e-8, atol=1e-8)


def test_adrc_observer_recovers_the_total_disturbance():
    """On the exact sampled model y'' = f + b0 u with f constant, the ESO converges to (y, y', f)
    and the loop to the reference: gravity, unknown to the law, is estimated as f = -g."""
    cfg = make_config(law="adrc")
    ctrl = laws.base.ReferenceController(laws.build(cfg))
    T, v = cfg.sample_time, cfg.vehicle
    b0 = 1 / v.m
    state = np.zeros(2)  # z, z'
    ref = np.r_[1.0, np.zeros(11)]
    for _ in range(20000):
        y = np.r_[state[0], 0, 0, 0, state[1], 0, 0, 0]
        U1 = ctrl.step(y, ref)[0]
        acc = -v.g + b0 * U1  # level attitude: u = U1
        state = np.array([state[0] + T * state[1] + T * T / 2 * acc, state[1] + T * acc])
    x = ctrl.state()
    assert x[8] == pytest.approx(-v.g, rel=1e-6)  # x3_z, the total disturbance
    assert x[0] == pytest.approx(1.0, abs=1e-6) and state[0] == pytest.approx(1.0, abs=1e-6)


def test_law_switch_on_any_configuration(tmp_path):
    """`law = "lqr"` in the paper's file, which has no [lqr] section, takes the defaults."""
    text = DEFAULT_TOML.read_text()
    for law in ("lqr", "adrc"):
        path = tmp_path / f"{law}.toml"
        path.write_text(text.replace('law = "asmc"', f'law = "{law}"'))
        proc = run_cli("generate", path, "-o", tmp_path / "out")
        assert proc.returncode == 0, proc.stderr
        assert f"{laws.LAWS[law].title}" in (tmp_path / "out" / "asmc" / "asmc.c").read_text()


@pytest.mark.parametrize("law", BASELINES)
@pytest.mark.parametrize("precision", ["double", "float"])
def test_generated_c_per_step(compiled_law, law, precision):
    _, program, c = compiled_law(law, precision)
    a = step_agreement(program, c, n=5000, seed=13)
    if precision == "double":
        assert a.passed and a.max_rel_error <= DOUBLE_REL_TOL, a
    else:
        assert a.passed and a.max_ulps <= FLOAT_ULP_TOL, a


@pytest.mark.parametrize("law", BASELINES)
def test_generated_c_in_closed_loop(compiled_law, law):
    cfg, program, c = compiled_law(law)
    sc = SCENARIOS["paper"]
    loop, tc, _ = closed_loop_agreement(
        program, c, make_plant(cfg, sc), sc, cfg.sample_time, CLOSED_LOOP_TOL["double"]
    )
    assert loop.passed and loop.max_state_error <= 1e-9, loop
    final = tc.y[-1, :4]
    np.testing.assert_allclose(final, [8.0, 0.5, 0.5, 0.5], atol=0.8 if law == "lqr" else 0.1)


def test_lqr_with_integral_action_keeps_the_integral_in_c(tmp_path):
    cfg = make_config(**INTEGRAL)
    program, c = pipeline.c_controller(cfg, tmp_path)
    a = step_agreement(program, c, n=2000, seed=3)
    assert a.passed, a
    y = np.zeros(8)
    ref = np.r_[1.0, 0.1, 0.1, 0.1, np.zeros(8)]
    c.initialize()
    c.step(y, ref)
    np.testing.assert_allclose(c.state(), cfg.sample_time * ref[:4])


def test_a_design_is_a_value():
    """The gains computed at generate time cannot be changed afterwards by whoever holds them
    (the same design serves the code, the reference and the checks)."""
    import dataclasses

    gains = lqr.design(make_config(law="lqr"))[0]
    with pytest.raises(dataclasses.FrozenInstanceError):
        gains.kp = 0.0
    assert hash(gains) == hash(dataclasses.replace(gains))


def test_a_design_with_a_pole_on_the_unit_circle_is_refused(monkeypatch):
    """Marginal stability is not stability: |z| = 1 exactly is refused, as is |z| > 1."""
    import dataclasses

    cfg = make_config(law="lqr")
    gains = lqr.design(cfg)
    for radius in (1.0, 1.5):
        bad = tuple(dataclasses.replace(g, poles=(complex(radius), 0.5)) for g in gains)
        monkeypatch.setattr(lqr, "design", lambda c, bad=bad: bad)
        assert [f.key for f in lqr.check(cfg)] == [f"lqr.q_error[{i}]" for i in range(4)]
    monkeypatch.setattr(
        lqr,
        "design",
        lambda c: tuple(dataclasses.replace(g, poles=(complex(1 - 1e-12), 0.5)) for g in gains),
    )
    assert lqr.check(cfg) == []


def test_lqr_weights_take_one_value_per_channel():
    """Four channels (z, phi, theta, psi), four weights of each kind: a list of four is taken as
    written, a fifth value is refused by name."""
    weights = {"lqr.q_error": [2.0, 300.0, 300.0, 100.0], "lqr.q_rate": [0.1, 1.0, 1.0, 2.0]}
    cfg = make_config(law="lqr", **weights)
    assert cfg.params.q_error == (2.0, 300.0, 300.0, 100.0)
    assert cfg.params.q_rate == (0.1, 1.0, 1.0, 2.0)
    for key in ("lqr.q_error", "lqr.q_rate", "lqr.q_integral", "lqr.r"):
        with pytest.raises(UserError, match=re.escape(key)):
            make_config(law="lqr", **{key: [1.0] * 5})


def test_bandwidth_weights_give_butterworth_poles_without_integral_action_by_default():
    """q_error = omega^4 against r = 1 on a double integrator: the closed loop's poles are the
    Butterworth pair omega e^(+-3j pi/4), sampled z = e^(s Ts); no integrator unless asked."""
    omega = [2.0, 10.0, 10.0, 5.0]
    weights = lqr.bandwidth_weights(omega)
    assert weights["q_integral"] == (0.0,) * 4
    cfg = make_config(law="lqr", **{f"lqr.{k}": list(v) for k, v in weights.items()})
    for gains, w in zip(lqr.design(cfg), omega):
        assert gains.ki == 0.0 and len(gains.poles) == 2
        expected = np.exp(w * np.exp(1j * np.array([0.75, -0.75]) * np.pi) * cfg.sample_time)
        got = sorted(gains.poles, key=lambda z: z.imag)
        np.testing.assert_allclose(got, sorted(expected, key=lambda z: z.imag), rtol=1e-5)


@pytest.mark.parametrize(
    "law,edit,needle",
    [
        # a drag kz/m of 1e28 /s: moving the altitude costs accelerations of 1e28 times the
        # speed, so the optimal loop keeps a pole at 1 to a double's precision
        ("lqr", ("m = ", "1e-30"), "a pole of magnitude 1"),
        ("lqr", ("Jx = ", "1e-300"), "design fails numerically"),
        ("lqr", ("m = ", "1e300"), "design fails numerically"),
        ("adrc", ("m = ", "1e-300"), "a pole of magnitude 1"),  # a drag of 1e298 /s
    ],
)
def test_a_baseline_whose_design_fails_numerically_is_one_line(tmp_path, capsys, law, edit, needle):
    """Positive, finite, extreme values: the Riccati equation or the observer's matrices fail,
    or give a loop that the design check refuses; that is the configuration's problem, named in
    one line with exit 2, not a traceback."""
    import re

    from asmcgen import cli
    from asmcgen.config import shipped_config_path

    key, value = edit
    text = re.sub(rf"(?m)^{key}\S+", key + value, shipped_config_path(law).read_text(), count=1)
    path = tmp_path / "extreme.toml"
    path.write_text(text)
    assert cli.main(["generate", str(path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and str(path) in err[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("changes", [{"law": "lqr"}, INTEGRAL])
def test_lqr_gain_constants_are_numbered_by_channel_one_to_four(changes):
    """The generated constants Kp1..Kp4, Kd1..Kd4 (and Ki1..Ki4 with integral action) are the
    gains of channels z, phi, theta, psi in that order, each that channel's Riccati gain."""
    cfg = make_config(**changes)
    values = {c.name: c.value for c in laws.build(cfg).constants}
    for n, (kp, kd, ki) in enumerate(lqr_gains(cfg.params, cfg.vehicle, cfg.sample_time), 1):
        np.testing.assert_allclose(values[f"Kp{n}"], kp, rtol=1e-7)
        np.testing.assert_allclose(values[f"Kd{n}"], kd, rtol=1e-7)
        if ki:
            np.testing.assert_allclose(values[f"Ki{n}"], ki, rtol=1e-7)
    assert "Kp0" not in values and "Kp5" not in values


def test_the_adrc_design_check_judges_the_loop_the_law_flies():
    """`closed_loop` is the map of one step on (y, y', x1, x2, x3, u_last) at hover: column by
    column, the law's own step (CasADi) on a unit state, the plant sampled by zero-order hold in
    closed form. The check's spectral radius is that of the loop the generated code closes."""
    cfg = make_config(law="adrc")
    program = laws.build(cfg)
    f, pv, T, p = program.function(), program.parameter_values(), cfg.sample_time, cfg.params
    for i, ((a, b), ch) in enumerate(zip(channel_models(cfg.vehicle), hover.channels(cfg.vehicle))):
        Ad, Bd = sampled(a, b, T)
        columns = []
        for j in range(6):
            unit = np.eye(6)[j]
            y, x = np.zeros(8), np.zeros(16)
            y[[i, 4 + i]] = unit[:2]
            x[[i, 4 + i, 8 + i, 12 + i]] = unit[2:]
            u, xn = (np.asarray(v).ravel() for v in f(y, np.zeros(12), x, pv))
            plant = Ad @ unit[:2] + Bd.ravel() * u[i]  # level: U1 is the channel's u
            columns.append(np.r_[plant, xn[[i, 4 + i, 8 + i, 12 + i]]])
        flown = np.column_stack(columns)
        judged = adrc.closed_loop(ch, p.omega_c[i], p.omega_o[i], T)
        np.testing.assert_allclose(judged, flown, rtol=1e-9, atol=1e-12 * np.abs(flown).max())


def test_adrc_default_bandwidths_match_the_sliding_motion_of_table_2():
    """The ADRC defaults are documented as the nominal loop whose -3 dB bandwidth equals that
    of ASMC's sliding motion e' = -c e with Table 2's c = (1, 4, 4, 4) (NOTES.md): c rad/s.
    The nominal loop of bandwidth omega_c is the critically damped pair omega_c^2/(s + omega_c)^2;
    its -3 dB frequency is found here by bisection on |H(j w)|^2 = 1/2."""
    from asmcgen.laws import adrc

    params = adrc.Params()
    for c, wc, wo in zip((1.0, 4.0, 4.0, 4.0), params.omega_c, params.omega_o):
        lo, hi = 0.0, 10 * wc
        for _ in range(200):
            w = (lo + hi) / 2
            gain2 = wc**4 / (w**2 + wc**2) ** 2
            lo, hi = (w, hi) if gain2 > 0.5 else (lo, w)
        assert lo == pytest.approx(c, rel=1e-3)  # the defaults are rounded to 3 decimals
        assert wo == pytest.approx(10 * wc, rel=1e-3)  # the observer ten times faster


def test_the_lqr_inertia_constants_say_which_is_the_mass():
    """hover.py: 1/b is m for altitude (b = 1/m), Jx/L, Jy/L, Jz/f for the angles: the
    generated C labels the altitude's as the mass, m, and no other."""
    from asmcgen import pipeline

    cfg = make_config(law="lqr")
    _, files = pipeline.generate(cfg)
    labels = {
        n: line.split("/*", 1)[1]
        for n in range(1, 5)
        for line in files[f"{cfg.name}.c"].splitlines()
        if f"_inertia{n} =" in line
    }
    assert labels[1].strip() == "1/b of the hover linearization: m */"
    assert all(labels[n].strip() == "1/b of the hover linearization */" for n in (2, 3, 4))

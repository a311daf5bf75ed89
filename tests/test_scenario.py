"""`[scenario]`: the configuration's own reference and disturbances, chosen by default or by
`--scenario NAME`."""

import copy
import dataclasses
import re
import tomllib

import casadi as ca
import numpy as np
import pytest

from asmcgen import config as cfgmod
from asmcgen import laws
from asmcgen.errors import UserError
from asmcgen.sim import DIVERGENCE, SCENARIOS, make_plant, scenario_of, simulate

from conftest import DEFAULT_TOML, run_cli

OWN = {
    "name": "wave",
    "duration": 12.0,
    "step": [1.0, 0.0, 0.1, 0.0],
    "ramp": [0.05, 0.0, 0.0, 0.01],
    "amplitude": [0.5, 0.1, 0.0, 0.2],
    "frequency": [0.7, 2.0, 0.0, 1.3],
    "disturbance": [0, 0, 0.5, 0.2, 0.2, 0.1],
    "disturbance_frequency": [1, 1, 2, 3, 3, 0.5],
}


def _cfg(scenario=None):
    raw = copy.deepcopy(cfgmod.read_toml(DEFAULT_TOML))
    if scenario is not None:
        raw["scenario"] = scenario
    return cfgmod.parse(raw, "<test>", laws.sections())


def test_the_reference_and_its_derivatives_agree_by_finite_differences():
    sc = scenario_of(_cfg(OWN))
    assert sc.name == "wave" and sc.window == (6.0, 12.0) and sc.duration == 12.0
    h = 1e-5
    for t in (0.0, 1.3, 7.7):
        r0, rp, rm = sc.reference(t), sc.reference(t + h), sc.reference(t - h)
        np.testing.assert_allclose((rp[:4] - rm[:4]) / (2 * h), r0[4:8], atol=1e-8)
        np.testing.assert_allclose((rp[4:8] - rm[4:8]) / (2 * h), r0[8:12], atol=1e-6)
    assert sc.reference(0.0)[0] == 1.0
    d = ca.Function("d", [t := ca.SX.sym("t")], [ca.vertcat(*sc.disturbance(t))])
    np.testing.assert_allclose(
        np.array(d(0.4)).ravel(),
        np.array(OWN["disturbance"]) * np.sin(np.array(OWN["disturbance_frequency"]) * 0.4),
        atol=1e-15,
    )


def test_a_configuration_without_scenario_flies_the_papers_and_keeps_its_hash():
    cfg = _cfg()
    assert scenario_of(cfg) is SCENARIOS["paper"] and "scenario" not in cfg.normalized()
    assert cfg.sha256() == laws.load_config().sha256()
    own = _cfg(OWN)
    assert own.sha256() != cfg.sha256()
    assert scenario_of(own, "paper") is SCENARIOS["paper"]
    with pytest.raises(UserError, match="unknown; <test> has paper, wave"):
        scenario_of(own, "hover")


@pytest.mark.parametrize(
    "change, words",
    [
        ({"window": [8.0, 30.0]}, "scenario.window"),
        ({"name": "paper"}, "scenario.name"),
        ({"bounds": [0.02, 0.0, 0.01, 0.01]}, "scenario.bounds[1]"),
        ({"stepp": [1, 0, 0, 0]}, "did you mean 'step'"),
    ],
)
def test_a_bad_scenario_is_refused_naming_the_key(change, words):
    with pytest.raises(UserError, match=words.replace("[", r"\[").replace("]", r"\]")):
        _cfg({**OWN, **change})


def test_simulate_flies_the_configurations_scenario_by_default(tmp_path):
    raw = cfgmod.read_toml(DEFAULT_TOML)
    path = tmp_path / "hover.toml"
    path.write_text(
        DEFAULT_TOML.read_text() + '\n[scenario]\nname = "hover"\nduration = 10.0\n'
        "step = [1.0, 0.0, 0.0, 0.0]\n"
    )
    r = run_cli("simulate", path, "-o", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("hover: 10 s") and (tmp_path / "out" / "hover.csv").is_file()
    assert raw  # the shipped file is untouched
    r = run_cli("simulate", path, "--scenario", "nope", "-o", tmp_path / "out2")
    assert r.returncode == 2 and "--scenario nope" in r.stderr


WAYPOINTS = {
    "name": "tour",
    "duration": 10.0,
    "waypoints": [[1.0, 0.0, 0.0, 0.0, 0.0], [3.0, 2.0, 0.1, -0.2, 0.0], [7.0, 1.0, 0.0, 0.0, 0.4]],
}


def _quintic(t, t0, t1, x0, x1):
    """The minimum-jerk move written out: x0 + (x1 - x0) (10 s^3 - 15 s^4 + 6 s^5), s the
    fraction of [t0, t1] elapsed, and its time derivatives."""
    T, d = t1 - t0, x1 - x0
    s = (t - t0) / T
    return (
        x0 + d * (10 * s**3 - 15 * s**4 + 6 * s**5),
        d * (30 * s**2 - 60 * s**3 + 30 * s**4) / T,
        d * (60 * s - 180 * s**2 + 120 * s**3) / T**2,
    )


def test_waypoints_blend_quintically_and_hold_before_the_first_and_after_the_last():
    sc = scenario_of(_cfg(WAYPOINTS))
    rows = WAYPOINTS["waypoints"]
    for t in (0.0, 0.5, 1.0):  # before the first waypoint: its row, at rest
        np.testing.assert_array_equal(sc.reference(t), np.zeros(12))
    for t in (7.0, 8.5, 10.0):
        np.testing.assert_array_equal(sc.reference(t)[:4], rows[2][1:])
        np.testing.assert_array_equal(sc.reference(t)[4:], np.zeros(8))
    for t, (a, b) in ((1.7, (0, 1)), (2.999, (0, 1)), (3.0, (1, 2)), (5.2, (1, 2))):
        r = sc.reference(t)
        for i in range(4):
            x, dx, ddx = _quintic(t, rows[a][0], rows[b][0], rows[a][1 + i], rows[b][1 + i])
            np.testing.assert_allclose([r[i], r[4 + i], r[8 + i]], [x, dx, ddx], atol=1e-12)
    # continuous position, speed and acceleration through a waypoint, zero speed there
    before, after = sc.reference(3.0 - 1e-9), sc.reference(3.0)
    np.testing.assert_allclose(before, after, atol=1e-6)
    np.testing.assert_allclose(after[4:], 0.0, atol=1e-12)
    # the peak speed of a move of D in T: 1.875 D / T (2 m in 2 s on z)
    peak = max(abs(sc.reference(t)[4]) for t in np.linspace(1.0, 3.0, 2001))
    assert peak == pytest.approx(1.875 * 2.0 / 2.0, rel=1e-6)


def test_waypoints_add_to_the_other_terms():
    sc = scenario_of(_cfg({**WAYPOINTS, "step": [1.0, 0, 0, 0], "ramp": [0.1, 0, 0, 0]}))
    x, dx, ddx = _quintic(2.0, 1.0, 3.0, 0.0, 2.0)
    np.testing.assert_allclose(sc.reference(2.0)[[0, 4, 8]], [1.0 + 0.2 + x, 0.1 + dx, ddx])


@pytest.mark.parametrize(
    "rows, words",
    [
        ([[1.0, 0, 0, 0, 0], [1.0, 1, 0, 0, 0]], "scenario.waypoints[1][0]: t = 1 s is not after"),
        ([[2.0, 0, 0, 0, 0], [1.0, 1, 0, 0, 0]], "scenario.waypoints[1][0]: t = 1 s is not after"),
        ([[11.0, 0, 0, 0, 0]], "scenario.waypoints[0][0]: t = 11 s is outside the flight"),
        ([[-1.0, 0, 0, 0, 0]], "scenario.waypoints[0][0]: t = -1 s is outside the flight"),
        ([[1.0, 0, 0, 0]], "scenario.waypoints[0]: expected a list of 5 finite numbers"),
        ([[1.0, 0, 0, 0, float("nan")]], "scenario.waypoints[0][4]: expected a finite number"),
        ([1.0, 0, 0, 0, 0], "scenario.waypoints[0]: expected a list of 5"),
        ("up", "scenario.waypoints: expected a list of rows of 5 finite numbers each"),
        ([[float(j), 0, 0, 0, 0] for j in range(300)], "scenario.waypoints: 300 rows, at most"),
    ],
)
def test_bad_waypoints_are_refused_in_one_line_naming_the_key(rows, words):
    duration = 400.0 if len(rows) == 300 else 10.0
    with pytest.raises(UserError, match=re.escape(words)) as err:
        _cfg({**WAYPOINTS, "duration": duration, "waypoints": rows})
    assert "\n" not in str(err.value)


def test_an_empty_waypoint_list_keeps_the_hash_of_a_scenario_without_one():
    assert _cfg({**OWN, "waypoints": []}).sha256() == _cfg(OWN).sha256()


def test_several_named_scenarios_are_chosen_by_name(tmp_path):
    text = DEFAULT_TOML.read_text() + (
        '\n[[scenario]]\nname = "hover"\nduration = 4.0\nstep = [1.0, 0.0, 0.0, 0.0]\n'
        '\n[[scenario]]\nname = "climb"\nduration = 4.0\n'
        "waypoints = [[0.5, 0, 0, 0, 0], [2.5, 1.5, 0.05, 0, 0]]\n"
    )
    path = tmp_path / "two.toml"
    path.write_text(text)
    cfg = laws.load_config(path)
    assert [s.name for s in cfg.scenarios] == ["hover", "climb"]
    assert scenario_of(cfg).name == "hover"  # the first is the default
    assert scenario_of(cfg, "climb").reference(3.0)[0] == 1.5
    assert sorted(cfgmod.parse(tomllib.loads(text), "<t>", laws.sections()).normalized()) == sorted(
        cfg.normalized()
    )
    with pytest.raises(UserError, match="unknown; .* has climb, hover, paper"):
        scenario_of(cfg, "loop")
    r = run_cli("simulate", path, "--scenario", "climb", "-o", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("climb: 4 s") and (tmp_path / "out" / "climb.csv").is_file()
    same = text.replace('name = "climb"', 'name = "hover"')
    with pytest.raises(UserError, match=re.escape("scenario[1].name: 'hover' is also the name")):
        cfgmod.parse(tomllib.loads(same), "<t>", laws.sections())
    with pytest.raises(UserError, match=re.escape("scenario[1].window")):
        cfgmod.parse(tomllib.loads(text + "window = [1.0, 9.0]\n"), "<t>", laws.sections())


class _Scripted:
    """A controller that commands `u(k)` at its k-th step."""

    def __init__(self, u):
        self.u, self.k = u, 0

    def initialize(self):
        self.k = 0

    def state(self):
        return np.zeros(1)

    def step(self, y, ref):
        self.k += 1
        return np.asarray(self.u(self.k - 1), dtype=float)


def test_a_flight_stops_at_its_first_sample_beyond_the_threshold_or_not_finite():
    cfg = _cfg()
    sc = SCENARIOS["paper"]
    plant = make_plant(cfg, sc)
    Ts = cfg.sample_time
    # 2000 N of thrust on 2.33 kg: z runs away, beyond 50 m + 8 m at t = sqrt(2 * 58 / a)
    tr = simulate(
        _Scripted(lambda k: [2000.0, 0, 0, 0]), plant, sc, Ts, ("b",), stop_beyond=DIVERGENCE
    )
    e = np.abs(tr.tracking_error()[:, 0])
    assert tr.stopped.channel == "z" and tr.stopped.limit == 50.0
    assert e[-1] > 50 and np.all(e[:-1] <= 50) and tr.stopped.t == tr.t[-1]
    a = (2000.0 - cfg.vehicle.m * cfg.vehicle.g) / cfg.vehicle.m
    assert tr.t[-1] == pytest.approx(np.sqrt(2 * 58 / a), abs=0.01)
    assert "|e_z| = " in tr.stopped.describe() and "beyond 50 m" in tr.stopped.describe()
    # a non-finite command at step 7: the data end at the sample before it
    tr = simulate(
        _Scripted(lambda k: [np.nan if k == 7 else 20.0, 0, 0, 0]),
        plant,
        sc,
        Ts,
        ("b",),
        stop_beyond=DIVERGENCE,
    )
    assert tr.stopped.channel == "U1" and tr.stopped.t == pytest.approx(7 * Ts)
    assert len(tr.t) == 7 and np.isfinite(tr.u).all()
    # without stop_beyond the whole scenario is flown, as before
    short = dataclasses.replace(sc, duration=1.0)
    tr = simulate(_Scripted(lambda k: [2000.0, 0, 0, 0]), plant, short, Ts, ("b",))
    assert tr.stopped is None and len(tr.t) == int(round(short.duration / Ts)) + 1

"""`asmcgen tune`: gains from the vehicle, its rotors and the step; the rotors' range in the
configuration and in the plants.

The acceptance test flies a vehicle that is not shipped, with numbers from its datasheet chosen
without the tuning rule in view: a 650 mm hexa-class frame flown as a quad."""

import math
import tomllib

import casadi as ca
import numpy as np
import pytest

from asmcgen import batch, laws, pipeline
from asmcgen import config as cfgmod
from asmcgen.model import ALLOCATION, rotor_saturation
from asmcgen.sim import Scenario, make_plant, simulate

from conftest import DEFAULT_TOML, run_cli

HEXA = """\
name = "hexa650"
sample_time = 0.002          # 500 Hz
[vehicle]
m = 1.9
g = 9.81
L = 0.325
Jx = 0.031
Jy = 0.033
Jz = 0.058
kx = 0.01
ky = 0.01
kz = 0.015
f = 0.018
thrust_max = 9.0             # N per rotor
[scenario]                   # a 1 m climb and 0.2 rad on every angle, the paper's sin(t)
name = "climb"
step = [1.0, 0.2, 0.2, 0.2]
disturbance = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
"""
STEPS = (1.0, 0.2, 0.2, 0.2)  # m, rad: a 1 m climb and 0.2 rad on every angle


def _tuned(tmp_path, text=HEXA):
    src = tmp_path / "in.toml"
    src.write_text(text)
    out = tmp_path / "tuned.toml"
    r = run_cli("tune", src, "-o", out)
    assert r.returncode == 0, r.stderr
    return out


def _parse(raw):
    return cfgmod.parse(raw, "<test>", laws.sections())


def test_a_tuned_vehicle_not_shipped_holds_its_scenario_30_percent_heavier(tmp_path):
    """Rigid-body plant, rotors saturated at [0, 9] N, true mass 1.3 x nominal, the paper's
    disturbances sin(t) on every channel: within 0.02 m and 0.01 rad over the second half."""
    cfg = laws.load_config(_tuned(tmp_path))
    assert cfg.scenario.name == "climb" and cfg.scenario.window == (10.0, 20.0)
    runner = batch.BatchRunner(batch.sources(cfg, "rigid"), tmp_path / "runner")
    v = np.array([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS])
    v[batch.VEHICLE_FIELDS.index("m")] *= 1.3
    dist = np.tile([1.0, 1.0, 0.0], (6, 1))  # A sin(w t + p): sin(t)
    ref = np.zeros(12)
    ref[:4] = STEPS
    duration = 20.0
    steps = int(round(duration / cfg.sample_time))
    xs, us, _ = runner.trajectory(steps, v, dist, ref, 12)
    states = batch.PLANTS["rigid"].states
    e = ref[:4] - xs[:, [states.index(n) for n in ("z", "phi", "theta", "psi")]]
    half = np.arange(steps + 1) * cfg.sample_time >= duration / 2 - 1e-12
    worst = np.abs(e[half]).max(axis=0)
    assert worst[0] <= 0.02 and np.all(worst[1:] <= 0.01), worst
    # the commands stayed within what four 9 N rotors deliver, and used it
    assert us[:, 0].max() <= 36.0 and us[:, 0].min() >= 0.0
    assert np.abs(us[:, 3]).max() == pytest.approx(18.0)


def test_every_tuned_value_says_how_it_was_derived(tmp_path):
    text = _tuned(tmp_path).read_text()
    lines = text.splitlines()
    section = None
    for i, line in enumerate(lines):
        if line.startswith("["):
            section = line.split("]")[0][1:]
        elif section in ("asmc", "guards") and "=" in line and not line.lstrip().startswith("#"):
            nxt = lines[i + 1] if i + 1 < len(lines) else ""
            assert "#" in line or nxt.lstrip().startswith("#"), line
    raw = tomllib.loads(text)
    # a complete configuration: the guards and what the scenario is judged by, written out
    assert set(raw["guards"]) == {"nonfinite", "cos_floor", "u_min", "u_max"}
    assert raw["scenario"]["duration"] == 20.0 and raw["scenario"]["window"] == [10.0, 20.0]
    assert raw["scenario"]["bounds"] == [0.02, 0.01, 0.01, 0.01]
    assert raw["vehicle"]["thrust_min"] == 0.0
    for key in ("duration", "window", "bounds"):
        assert lines[lines.index(f"{key} = {_toml(raw['scenario'][key])}") + 1].lstrip()[0] == "#"
    assert set(raw["asmc"]) >= {
        "c",
        "k",
        "gamma",
        "lambda",
        "boundary_layer",
        "beta0",
        "beta_min",
        "beta_max",
        "delta_max",
    }


def test_the_tuned_values_follow_the_rule_of_the_sampled_dynamics(tmp_path):
    """Against the vehicle's own numbers: beta0 the nominal lumped parameters (Sec. 3); the
    command limits what four rotors deliver (eq. 5); the sampled reaching dynamics contract by
    1 - Ts k/beta in [0, 1) at the nominal beta, and with the boundary layer's gain stay in
    [-0.5, 1) for every beta the projection allows."""
    cfg = laws.load_config(_tuned(tmp_path))
    p, Ts = cfg.params, cfg.sample_time
    betas = [
        1.9,
        0.015,
        0.031 / 0.325,
        (0.033 - 0.058) / 0.325,
        0.033 / 0.325,
        (0.058 - 0.031) / 0.325,
        0.058 / 0.018,
        (0.031 - 0.033) / 0.018,
    ]
    np.testing.assert_allclose(p.beta0, betas, rtol=1e-5)
    assert cfg.guards.u_max == (36.0, 18.0, 18.0, 18.0)
    assert cfg.guards.u_min == (0.0, -18.0, -18.0, -18.0)
    for i, j in enumerate((0, 2, 4, 6)):
        factor = 1 - Ts * p.k[i] / betas[j]
        assert 0 <= factor < 1
        assert p.beta_min[j] <= betas[j] <= p.beta_max[j]
        assert p.beta_max[j] >= 1.3 * betas[j]  # room for the heavier vehicle
        gain = p.k[i] + p.delta_max[i] / p.boundary_layer[i]
        for b in (p.beta_min[j], p.beta_max[j]):
            assert -0.5 - 1e-9 <= 1 - Ts * gain / b < 1
        assert Ts * p.c[i] < 0.1
    # and it passes every design check, the nominal flight included
    assert pipeline.generate(cfg)[1]


def _tune_text(text):
    """`tune`'s output in this process (the design checks of the CLI path are tested above)."""
    from asmcgen import tune as tunemod

    return tunemod.tune(tomllib.loads(text), "in.toml")


def _toml(x):
    return "[" + ", ".join(map(repr, x)) + "]" if isinstance(x, list) else repr(x)


def test_the_cosine_floor_is_where_the_rotors_stop_carrying_the_weight():
    """1.9 kg on four 9 N rotors: at |cos phi cos theta| = 1.9 * 9.81 / 36 the full thrust
    36 N just holds the weight; the floor sits there (the scenario's 0.2 rad tilts keep the
    cosine at 0.96, far above it)."""
    cfg = _parse(tomllib.loads(_tune_text(HEXA)))
    assert cfg.guards.cos_floor == pytest.approx(1.9 * 9.81 / 36.0, rel=1e-9)
    assert cfg.guards.nonfinite is True
    # a vehicle with a thrust-to-weight ratio of 12 keeps the default floor
    strong = HEXA.replace("thrust_max = 9.0", "thrust_max = 56.0")
    assert tomllib.loads(_tune_text(strong))["guards"]["cos_floor"] == 0.1


@pytest.mark.parametrize(
    "thrust_min, accel",
    [
        (0.0, 36.0 / 1.9 - 9.81),  # climbing binds: 9.137 m/s^2 up against g = 9.81 down
        (2.0, 9.81 - 8.0 / 1.9),  # falling binds: four 2 N rotors slow the fall to 5.60 m/s^2
    ],
    ids=["climbing", "falling"],
)
def test_the_altitude_slope_comment_names_the_limit_that_binds(thrust_min, accel):
    """An 8 m step makes the rotors bound c1 = sqrt(a / (2 * 8)); a is the smaller of climbing
    (4 thrust_max/m - g) and falling (g - 4 thrust_min/m, gravity, not the rotors)."""
    text = HEXA.replace("thrust_max = 9.0", f"thrust_max = 9.0\nthrust_min = {thrust_min}")
    text += "[tuning]\nstep = [8.0, 0.2, 0.2, 0.2]\n"
    out = _tune_text(text)
    c1 = tomllib.loads(out)["asmc"]["c"][0]
    assert c1 == pytest.approx(math.sqrt(accel / 16.0), rel=1e-9)
    lines = out.splitlines()
    i = next(j for j, ln in enumerate(lines) if ln.startswith("c = "))
    comment = " ".join(ln.strip("# ") for ln in lines[i + 1 : i + 5]).split("; phi:")[0]
    assert f"half of {accel:.3g} m/s^2" in comment, comment
    falling, climbing = 9.81 - 4 * thrust_min / 1.9, 36.0 / 1.9 - 9.81
    assert f"(g - 4 thrust_min/m = {falling:.3g})" in comment
    assert f"(4 thrust_max/m - g = {climbing:.3g})" in comment
    assert "the rotors give" not in comment
    assert min(falling, climbing) == pytest.approx(accel)


def test_a_motor_curve_gives_the_rotors_thrust_range(tmp_path):
    """[motors] without thrust_max: the rotor delivers the curve at pwm_max, here
    5e-5 * 400^2 + 2.5e-3 * 400 = 9 N, the hexa's own thrust_max; so the same gains and limits
    come out, and [motors] goes into OUT, which loads (its thrust_max agrees with the curve)."""
    from asmcgen import tune as tunemod

    curve = "[motors]\npwm_max = 400\nthrust_k2 = 5e-5\nthrust_k1 = 2.5e-3\n"
    text = HEXA.replace("thrust_max = 9.0             # N per rotor\n", "") + curve
    assert "thrust_max" not in text
    tuned = tomllib.loads(tunemod.tune(tomllib.loads(text), "motors.toml"))
    plain = tomllib.loads(tunemod.tune(tomllib.loads(HEXA), "hexa.toml"))
    assert tuned["vehicle"]["thrust_max"] == pytest.approx(9.0, rel=1e-12)
    assert tuned["motors"] == {"pwm_max": 400, "thrust_k2": 5e-5, "thrust_k1": 2.5e-3}
    for section in ("asmc", "guards"):
        for key, value in plain[section].items():
            want = value if isinstance(value, str) else pytest.approx(value, rel=1e-9)
            assert tuned[section][key] == want, (section, key)
    path = tmp_path / "out.toml"
    path.write_text(tunemod.tune(tomllib.loads(text), "motors.toml"))
    assert laws.load_config(path).motors.f_max == pytest.approx(9.0, rel=1e-12)


def test_values_given_in_the_input_are_kept(tmp_path):
    text = HEXA + "[asmc]\nc = [0.5, 3, 3, 2]\n"
    raw = tomllib.loads(_tuned(tmp_path, text).read_text())
    assert raw["asmc"]["c"] == [0.5, 3, 3, 2]


@pytest.mark.parametrize(
    "edit, words",
    [
        (
            lambda t: t.replace("thrust_max = 9.0             # N per rotor\n", ""),
            "vehicle.thrust_max: missing",
        ),
        (
            lambda t: t.replace("thrust_max = 9.0", "thrust_max = 4.0"),
            "in.toml: vehicle.thrust_max",
        ),
        (lambda t: t + "[tuning]\ncontraktion = 0.4\n", "did you mean 'contraction'"),
        (lambda t: t.replace("sample_time = 0.002", "sample_time = -1"), "sample_time"),
        (lambda t: t + "[lqr]\nr = 1979-05-27\n", "cannot be copied into the tuned file"),
        (lambda t: t + "[asmc]\nc = {a = 1}\n", "cannot be copied into the tuned file"),
        # the curve's thrust is not the given thrust_max: the refusal names the input
        (lambda t: t + "[motors]\npwm_max = 400\nthrust_k2 = 5e-5\n", "in.toml: vehicle"),
    ],
)
def test_a_bad_input_gives_one_line_and_writes_nothing(tmp_path, edit, words):
    src = tmp_path / "in.toml"
    src.write_text(edit(HEXA))
    out = tmp_path / "tuned.toml"
    r = run_cli("tune", src, "-o", out)
    assert r.returncode == 2 and words in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists() and list(tmp_path.iterdir()) == [src]


def test_values_copied_as_given_keep_every_digit_and_character(tmp_path):
    from asmcgen.tune import _fmt

    raw = _tuned_raw(tmp_path, HEXA.replace("m = 1.9", "m = 1.23456789012345"))
    assert raw["vehicle"]["m"] == 1.23456789012345
    for text in ('a "quoted" word', "back\\slash", "tab\tand\nnewline"):
        assert tomllib.loads(f"x = {_fmt(text)}")["x"] == text


def _tuned_raw(tmp_path, text):
    return tomllib.loads(_tuned(tmp_path, text).read_text())


def test_the_default_step_reaches_the_farthest_waypoint_of_every_scenario(tmp_path):
    """Waypoints add to the step, so a 1.5 m waypoint of a second scenario, with a 0.6 rad yaw
    waypoint, sets the largest excursion the gains are shaped for."""
    climb = HEXA.replace("[scenario]", "[[scenario]]")
    survey = (
        '[[scenario]]\nname = "survey"\n'
        "waypoints = [[0, 0, 0, 0, 0], [5, 1.5, 0, 0, -0.6], [10, 0.5, 0, 0, 0]]\n"
    )
    raw = _tuned_raw(tmp_path, climb + survey)
    (tmp_path / "h").mkdir()
    by_hand = _tuned_raw(tmp_path / "h", climb + survey + "[tuning]\nstep = [1.5, 0.2, 0.2, 0.6]\n")
    assert raw["asmc"] == by_hand["asmc"]
    assert [s["name"] for s in raw["scenario"]] == ["climb", "survey"]  # both kept, in order
    assert raw["scenario"][1]["waypoints"][1] == [5, 1.5, 0, 0, -0.6]
    assert raw["scenario"][1]["window"] == [10.0, 20.0]  # the second half, written out


def test_the_rotor_range_in_the_configuration():
    raw = cfgmod.read_toml(DEFAULT_TOML)
    plain = _parse(raw)
    assert "thrust_max" not in plain.normalized()["vehicle"]  # older files keep their hash
    assert math.isinf(plain.vehicle.thrust_max) and plain.guards.u_min == ()
    raw["vehicle"]["thrust_max"] = 12.0
    cfg = _parse(raw)
    assert cfg.guards.u_min == (0.0, -24.0, -24.0, -24.0)  # limits follow the rotors
    assert cfg.guards.u_max == (48.0, 24.0, 24.0, 24.0)
    raw["vehicle"]["thrust_min"] = 13.0
    with pytest.raises(cfgmod.UserError, match="not above thrust_min"):
        _parse(raw)
    del raw["vehicle"]["thrust_max"]
    with pytest.raises(cfgmod.UserError, match="thrust_min needs thrust_max"):
        _parse(raw)


def test_rotor_saturation_clamps_each_rotor_and_nothing_else():
    v = _parse(
        {
            **cfgmod.read_toml(DEFAULT_TOML),
            "vehicle": {
                **cfgmod.read_toml(DEFAULT_TOML)["vehicle"],
                "thrust_max": 9.0,
                "thrust_min": 1.0,
            },
        }
    ).vehicle
    within = ca.DM([20.0, 1.0, -2.0, 0.5])  # rotor forces 4.875..5.375 N
    np.testing.assert_allclose(
        np.array(rotor_saturation(v, within)).ravel(), within.full().ravel(), rtol=1e-14
    )
    np.testing.assert_allclose(
        np.array(rotor_saturation(v, ca.DM([100, 0, 0, 0]))).ravel(), [36, 0, 0, 0], atol=1e-12
    )
    # rotor 1 asked for 15 N, rotor 2 for -3 N: each clamped, then summed by eq. (5)
    U = ALLOCATION @ np.array([15.0, -3.0, 5.0, 5.0])
    np.testing.assert_allclose(
        np.array(rotor_saturation(v, ca.DM(U))).ravel(),
        ALLOCATION @ np.array([9.0, 1.0, 5.0, 5.0]),
        atol=1e-12,
    )


def test_the_batch_plant_saturates_as_the_python_plant_does(tmp_path):
    """The rotors' range in the C plant of the batch loop against the CasADi plant of `sim`,
    over 0.4 s of the hexa's climb, where U1 sits at 4 thrust_max."""
    cfg = laws.load_config(_tuned(tmp_path))
    runner = batch.BatchRunner(batch.sources(cfg, "rigid"), tmp_path / "runner")
    ref = np.zeros(12)
    ref[:4] = STEPS
    scen = Scenario(
        "climb", 0.4, lambda t: ref, lambda t: [ca.sin(t)] * 6, (0.0, 0.4), (0.02, 0.01, 0.01, 0.01)
    )
    steps = 200
    v = np.array([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS])
    xs, us, _ = runner.trajectory(steps, v, np.tile([1.0, 1.0, 0.0], (6, 1)), ref, 12)
    program, c = pipeline.c_controller(cfg, tmp_path / "c")
    tr = simulate(c, make_plant(cfg, scen, "rigid"), scen, cfg.sample_time, program.state_names())
    assert us[:, 0].max() == pytest.approx(36.0)
    np.testing.assert_allclose(xs, tr.x, atol=1e-9)


def test_the_float_sil_of_a_tuned_vehicle_has_a_limit_and_a_true_verdict_on_every_row(tmp_path):
    """No FAIL beside a value under its limit, no ok beside one above it; the estimates are
    compared relative to their own scale (beta_hat1 in kg, delta_hat4 in N)."""
    tuned = (
        _tuned(tmp_path).read_text().replace('law = "asmc"', 'law = "asmc"\nprecision = "float"')
    )
    path = tmp_path / "float.toml"
    path.write_text(tuned)
    r = run_cli("sil", path, "--samples", "300")
    rows = [ln for ln in r.stdout.splitlines() if ln.rstrip().endswith((" ok", " FAIL"))]
    assert len(rows) == 8, r.stdout
    for row in rows:
        *_, measured, limit, verdict = row.split()
        assert (verdict == "ok") == (float(measured) <= float(limit)), row
    assert r.returncode == 0 and "SIL passed" in r.stdout
    assert "scenario 'climb'" in r.stdout  # the configuration's own scenario


FLEET = ("crazyflie", "f450", "ardrone2_tuned", "paper_tuned")


@pytest.mark.parametrize("name", FLEET)
def test_the_fleet_is_tuned_from_its_vehicles_and_flies_its_own_scenario(tmp_path, name):
    """Each shipped tuned configuration is what `tune` writes from its vehicle, its generated
    code is committed, and it holds its scenario's bounds over the second half on the
    rigid-body plant with its rotors saturated."""
    from asmcgen import tune as tunemod
    from asmcgen.codegen.render import stale_diff
    from asmcgen.sim import scenario_of

    from conftest import ROOT

    vehicle = cfgmod.shipped_config_path("vehicles/" + name)
    assert tunemod.tune_file(vehicle) == cfgmod.shipped_config_path(name).read_text(), (
        "stale: run `make tune`"
    )
    cfg = laws.load_config(cfgmod.shipped_config_path(name))
    assert not stale_diff(pipeline.generate(cfg)[1], ROOT / "generated" / name)
    sc = scenario_of(cfg)
    runner = batch.BatchRunner(batch.sources(cfg, "rigid"), tmp_path / "runner")
    v = np.array([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS])
    amp = cfg.scenario.disturbance if cfg.scenario else (1.0,) * 6
    freq = cfg.scenario.disturbance_frequency if cfg.scenario else (1.0,) * 6
    dist = np.array([[a, w, 0.0] for a, w in zip(amp, freq)])
    ref = sc.reference(0.0)
    steps = int(round(sc.duration / cfg.sample_time))
    xs, us, _ = runner.trajectory(steps, v, dist, ref, 12)
    states = batch.PLANTS["rigid"].states
    e = ref[:4] - xs[:, [states.index(n) for n in ("z", "phi", "theta", "psi")]]
    t = np.arange(steps + 1) * cfg.sample_time
    w = (t >= sc.window[0] - 1e-12) & (t <= sc.window[1] + 1e-12)
    worst = np.abs(e[w]).max(axis=0)
    assert np.all(worst <= np.asarray(sc.bounds)), worst
    lo, hi = cfg.vehicle.rotor_limits()
    assert np.all(us <= np.asarray(hi) * (1 + 1e-6)) and np.all(us >= np.asarray(lo) - 1e-6)


def test_campaign_noise_streams_are_those_the_worst_runs_are_reflown_with(tmp_path):
    """Run r of a noisy block reads the stream seed + r * golden; one trajectory with that seed
    flies the same run (max |e| over the window and IAE agree to rounding)."""
    from asmcgen import montecarlo

    cfg = laws.load_config(cfgmod.shipped_config_path("f450"))
    c = montecarlo.Campaign(
        3, 2.0, 7, 0.3, noise=(0.01, 0.005, 0.005, 0.005, 0.05, 0.02, 0.02, 0.02)
    )
    vehicles, dist = montecarlo.sample(cfg, c)
    runner = batch.BatchRunner(batch.sources(cfg, "paper"), tmp_path / "runner")
    ref = np.zeros(12)
    ref[:4] = STEPS
    steps = c.steps(cfg)
    out = runner.run(
        steps,
        0,
        vehicles,
        dist,
        ref,
        np.array(montecarlo.DIVERGENCE),
        np.asarray(c.noise),
        c.noise_seed(0),
    )
    quiet = runner.run(steps, 0, vehicles, dist, ref, np.array(montecarlo.DIVERGENCE))
    for r in range(3):
        xs, _, _ = runner.trajectory(
            steps, vehicles[r], dist[r], ref, 8, np.asarray(c.noise), c.noise_seed(r)
        )
        e = np.abs(ref[:4] - xs[:, [0, 2, 4, 6]])
        i = batch.OUT_FIELDS.index("max_e_z")
        np.testing.assert_allclose(out[r, i : i + 4], e.max(axis=0), rtol=1e-12)
    assert not np.allclose(out[:, :4], quiet[:, :4])  # the noise did reach the controller

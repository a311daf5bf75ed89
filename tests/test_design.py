"""Design checks on every gain, adaptation included: the nominal flight at generate time
(`asmcgen.nominal`) refuses what diverges although k and c pass their per-channel checks, lists
every failing check in one message, warns about commands the rotors cannot deliver, and agrees
with the Python reference closed loop it stands in for."""

import copy
import time

import numpy as np
import pytest

from asmcgen import config as cfgmod
from asmcgen import laws, nominal, pipeline
from asmcgen.errors import UserError
from asmcgen.laws.base import ReferenceController
from asmcgen.sim import SCENARIOS, Scenario, make_plant, simulate

from conftest import DEFAULT_TOML, run_cli

# A 30 g micro quadrotor at 500 Hz (Crazyflie-class: 92 mm between opposite motors, inertias of
# published identifications), flown with the paper's c, gamma, lambda.
MICRO = {
    "name": "micro",
    "law": "asmc",
    "sample_time": 0.002,
    "vehicle": {
        "m": 0.03,
        "g": 9.81,
        "L": 0.046,
        "Jx": 1.4e-5,
        "Jy": 1.4e-5,
        "Jz": 2.2e-5,
        "kx": 0.0,
        "ky": 0.0,
        "kz": 0.0,
        "f": 0.006,
    },
    "asmc": {
        "c": [1.0, 4.0, 4.0, 4.0],
        "gamma": [4, 0.005, 3.2, 10, 3.2, 15, 220, 1],
        "lambda": [1.2, 1, 1, 1.2],
    },
}


def _parse(raw, source="<test>"):
    return cfgmod.parse(raw, source, laws.sections())


def _micro(k=None, **vehicle):
    raw = copy.deepcopy(MICRO)
    raw["vehicle"].update(vehicle)
    v = raw["vehicle"]
    betas = (v["m"], v["Jx"] / v["L"], v["Jy"] / v["L"], v["Jz"] / v["f"])
    # just under the largest stable k that the per-channel check prints: 2 beta / Ts
    raw["asmc"]["k"] = k or [0.99 * 2 * b / raw["sample_time"] for b in betas]
    return raw


def _paper(**changes):
    raw = cfgmod.read_toml(DEFAULT_TOML)
    for key, value in changes.items():
        section, _, last = key.rpartition(".")
        (raw.setdefault(section, {}) if section else raw)[last] = value
    return raw


def test_the_micro_vehicle_with_k_under_the_printed_limit_is_refused(tmp_path):
    cfg = _parse(_micro())
    assert laws.check(cfg) == []  # k and c alone pass: the adaptation diverges
    with pytest.raises(UserError) as exc:
        pipeline.generate(cfg)
    msg = str(exc.value)
    assert "diverges in phi" in msg and "asmc.gamma[2]" in msg and "\n" not in msg
    # the same through the command line: one line, exit 2, nothing written
    path = tmp_path / "micro.toml"
    path.write_text(_toml(_micro()))
    r = run_cli("generate", path, "-o", tmp_path / "out")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_the_refused_micro_flight_diverges_in_the_python_reference_loop_too():
    """A second implementation of the same loop: the law's CasADi reference and the CasADi
    plant, stepped from Python over the first 0.05 s."""
    cfg = _parse(_micro())
    program = laws.build(cfg)
    short = Scenario(
        "paper-0.05",
        0.05,
        SCENARIOS["paper"].reference,
        SCENARIOS["paper"].disturbance,
        (0.0, 0.05),
        SCENARIOS["paper"].bounds,
    )
    tr = simulate(
        ReferenceController(program),
        make_plant(cfg, short),
        short,
        cfg.sample_time,
        program.state_names(),
    )
    e_phi = np.abs(tr.tracking_error()[:, 1])
    assert not np.all(e_phi <= nominal.DIVERGED[1])
    fl = nominal.fly(cfg, program)
    assert fl.diverged_channel == 1
    first = int(np.argmax(~(e_phi <= nominal.DIVERGED[1])))
    assert fl.diverged_at == pytest.approx(tr.t[first])


def test_every_failing_channel_is_named_in_the_one_message_at_its_own_time():
    """The micro vehicle fails in phi, theta and psi: all three in the one refusal, each at the
    time the Python reference loop first crosses 1.5 rad on it; z, which the Python loop keeps
    within 50 m over that time, is not named."""
    cfg = _parse(_micro())
    program = laws.build(cfg)
    fl = nominal.fly(cfg, program)
    with pytest.raises(UserError) as exc:
        pipeline.generate(cfg)
    msg = str(exc.value)
    assert "\n" not in msg and msg.count("diverges") == 1 and "z at" not in msg
    short = Scenario("paper-0.05", 0.05, *_paper_parts())
    tr = simulate(ReferenceController(program), make_plant(cfg, short), short, cfg.sample_time, ())
    e = np.abs(tr.tracking_error())
    crossed = {
        i: float(tr.t[np.argmax(~(e[:, i] <= nominal.DIVERGED[i]))])
        for i in range(4)
        if not np.all(e[:, i] <= nominal.DIVERGED[i])
    }
    reported = {i: t for i, t, *_ in fl.failures}
    assert set(reported) == {1, 2, 3} and set(crossed) >= set(reported)
    for i, t in reported.items():
        assert t == pytest.approx(crossed[i])
        axis = nominal.AXES[i]
        assert f"in {axis} at t = {t:.4g} s (|e_{axis}| = " in msg
        assert nominal.channel_keys("asmc", i) in msg
    assert 0 not in crossed or crossed[0] > max(reported.values())


def test_a_loop_that_does_not_settle_below_the_limit_is_not_called_divergent():
    """The paper's vehicle climbing 8 m with its thrust capped just under its weight: it sinks,
    its error grows to about 10 m over the last quarter, below 50 m: refused as not settling."""
    cfg = _parse(
        _paper(
            **{
                "guards.u_min": [0.0, -50.0, -50.0, -50.0],
                "guards.u_max": [22.8, 50.0, 50.0, 50.0],  # m g = 22.86 N
                "scenario.name": "climb",
                "scenario.step": [8.0, 0.0, 0.0, 0.0],
            }
        )
    )
    with pytest.raises(UserError) as exc:
        pipeline.generate(cfg)
    msg = str(exc.value)
    assert "does not settle in z (|e_z| = " in msg and "diverges" not in msg
    fl = nominal.fly(cfg, laws.build(cfg))
    assert [(i, why) for i, _, why, _ in fl.failures] == [(0, "settle")]
    assert 8.0 < fl.max_error[0] < nominal.DIVERGED[0]


def _paper_parts():
    p = SCENARIOS["paper"]
    return p.reference, p.disturbance, (0.0, 0.05), p.bounds


def test_the_nominal_flight_reproduces_the_reference_closed_loop():
    """Final errors of the C flight against the Python loop over a 2 s piece of the scenario."""
    cfg = _parse(_paper())
    program = laws.build(cfg)
    short = Scenario(
        "paper-2",
        2.0,
        SCENARIOS["paper"].reference,
        SCENARIOS["paper"].disturbance,
        (0.0, 2.0),
        SCENARIOS["paper"].bounds,
    )
    tr = simulate(
        ReferenceController(program),
        make_plant(cfg, short),
        short,
        cfg.sample_time,
        program.state_names(),
    )
    fl = nominal.fly(cfg, program, short)
    assert fl.diverged_at is None
    quarter = tr.t >= 1.5 - 1e-12
    np.testing.assert_allclose(
        fl.final_error, np.abs(tr.tracking_error()[quarter]).max(axis=0), rtol=1e-9, atol=1e-12
    )
    np.testing.assert_allclose(fl.max_command, np.abs(tr.u).max(axis=0), rtol=1e-9)
    assert fl.min_thrust == pytest.approx(tr.u[:, 0].min(), rel=1e-9)


def test_every_failing_check_is_listed_in_one_message():
    # at 200 Hz, the paper's k1 = 1000 and a yaw gain of 3000 both exceed 2 beta / Ts
    cfg = _parse(_paper(sample_time=0.005, **{"asmc.k": [1000.0, 20.0, 20.0, 3000.0]}))
    with pytest.raises(UserError) as exc:
        pipeline.generate(cfg)
    msg = str(exc.value)
    assert "2 design checks fail" in msg and "asmc.k[0]" in msg and "asmc.k[3]" in msg


def test_negative_thrust_and_commands_beyond_the_rotors_are_warned_about():
    # a 1.2 kg 450 mm frame at 500 Hz with the paper's gains: U1 = k1 s1 swings to -5000 N
    raw = _paper(
        sample_time=0.002,
        **{
            "vehicle.m": 1.2,
            "vehicle.L": 0.225,
            "vehicle.Jx": 0.011,
            "vehicle.Jy": 0.011,
            "vehicle.Jz": 0.021,
            "vehicle.f": 0.016,
        },
    )
    warnings = []
    pipeline.generate(_parse(raw), warn=warnings.append)
    assert any("U1 goes negative" in w for w in warnings)
    # with its rotors' range and wider explicit limits, the peak command is named too
    raw["vehicle"]["thrust_max"] = 6.0
    raw["guards"] = {"u_min": [-1e4] * 4, "u_max": [1e4] * 4}
    warnings = []
    pipeline.generate(_parse(raw), warn=warnings.append)
    assert any("peak |U1|" in w and "24 N" in w for w in warnings)


def test_the_shipped_configurations_fly_their_nominal_loop_without_an_error():
    # (lqr.toml and adrc.toml do get the negative-thrust warning: no rotor range is given)
    for name in ("asmc", "lqr", "adrc", "ardrone2"):
        cfg = laws.load_config(cfgmod.shipped_config_path(name))
        found = nominal.findings(cfg, laws.build(cfg))
        assert [f for f in found if f.severity == "error"] == [], name


def test_the_flight_check_costs_little_once_its_structure_is_compiled():
    cfg = _parse(_paper())
    program = laws.build(cfg)
    nominal.findings(cfg, program)  # the first one may compile
    times = []
    for _ in range(5):
        t = time.perf_counter()
        nominal.findings(cfg, laws.build(cfg))
        times.append(time.perf_counter() - t)
    assert sorted(times)[2] < 0.2


def _toml(raw) -> str:
    lines = []
    for key, value in raw.items():
        if not isinstance(value, dict):
            lines.append(f"{key} = {_value(value)}")
    for key, value in raw.items():
        if isinstance(value, dict):
            lines.append(f"[{key}]")
            lines += [f"{k} = {_value(v)}" for k, v in value.items()]
    return "\n".join(lines) + "\n"


def _value(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return repr(float(v)) if not isinstance(v, bool) else str(v).lower()


def test_build_refuses_a_step_that_is_not_the_targets_sensor_rate(tmp_path):
    # the paper's 1 ms controller into the AR.Drone, whose navigation board sends 200 Hz
    r = run_cli("build", DEFAULT_TOML, "--target", "ardrone2", "-o", tmp_path / "build")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "200 Hz" in r.stderr and "--any-rate" in r.stderr
    assert not (tmp_path / "build").exists()


def test_simulate_of_a_diverging_design_exits_1_naming_the_channel_without_a_warning(tmp_path):
    """The paper's gains at 200 Hz with strict = false: generated with a warning, flown to
    overflow; no Python warning of any kind on the way."""
    import subprocess
    import sys

    path = tmp_path / "p200.toml"
    path.write_text(
        DEFAULT_TOML.read_text().replace(
            "sample_time = 0.001", "sample_time = 0.005\nstrict = false"
        )
    )
    r = subprocess.run(
        [
            sys.executable,
            "-W",
            "error",
            "-m",
            "asmcgen.cli",
            "simulate",
            path,
            "-o",
            tmp_path / "out",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1, r.stderr
    assert "the flight diverged in z (|e_z| = " in r.stderr and "beyond 50 m" in r.stderr
    assert "Traceback" not in r.stderr and "Warning" not in r.stderr.replace("warning:", "")
    # stopped at the first sample beyond 50 m: the data end there, finite, and so do the figures
    data = np.genfromtxt(tmp_path / "out" / "paper.csv", delimiter=",", names=True)
    e_z = np.abs(data["refz"] - data["xz"])
    assert np.all(np.isfinite(data.view((float, len(data.dtype)))))
    assert e_z[-1] > 50 and np.all(e_z[:-1] <= 50) and data["t"][-1] < 20
    t_stop = float(r.stderr.split("t = ")[1].split(" s")[0])
    assert t_stop == pytest.approx(data["t"][-1])


def test_the_virtual_drone_refuses_a_step_that_is_not_its_navboards_rate(tmp_path):
    # the same 1 ms controller on the virtual AR.Drone, whose navigation board sends 200 Hz
    out = tmp_path / "vd"
    r = run_cli("vdrone", DEFAULT_TOML, "-o", out)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "200 Hz" in r.stderr and "--any-rate" in r.stderr
    assert not out.exists()

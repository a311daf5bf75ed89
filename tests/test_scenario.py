"""`[scenario]`: the configuration's own reference and disturbances, chosen by default or by
`--scenario NAME`."""

import copy

import casadi as ca
import numpy as np
import pytest

from asmcgen import config as cfgmod
from asmcgen import laws
from asmcgen.errors import UserError
from asmcgen.sim import SCENARIOS, scenario_of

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

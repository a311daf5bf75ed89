"""Guards in the generated code and design checks before any code is emitted: non-finite inputs
and results, the tilt floor of Assumption 2, command limits, their status bits; every guard off
gives exactly the paper's law; a design that diverges at its sample time is refused."""

import math
import re

import numpy as np
import pytest

from asmcgen import laws, pipeline
from asmcgen.errors import UserError
from asmcgen.sil import random_samples, step_agreement

from conftest import DEFAULT_TOML, make_config, run_cli

NONFINITE, TILT_FLOOR, SATURATED = 1, 2, 4
OFF = {"guards.nonfinite": False, "guards.cos_floor": 0.0}
LIMITS = {"guards.u_min": [0.0, -5.0, -5.0, -50.0], "guards.u_max": [60.0, 5.0, 5.0, 50.0]}


def _controller(tmp_path, law="asmc", **changes):
    cfg = make_config(law=law, name=law, **changes)
    program, c = pipeline.c_controller(cfg, tmp_path)
    return cfg, program, c


def _hover():
    y = np.zeros(8)
    ref = np.r_[1.0, 0.1, 0.1, 0.1, np.zeros(8)]
    return y, ref


@pytest.mark.parametrize("law", laws.LAWS.names())
def test_a_non_finite_input_holds_the_last_command_and_the_state(tmp_path, law):
    _, _, c = _controller(tmp_path, law)
    y, ref = _hover()
    bad = y.copy()
    bad[3] = math.nan
    u0 = c.step(bad, ref)  # before any valid command: zero
    assert c.last_status == NONFINITE and not u0.any()
    assert not c.state().any()  # the initial state (all zeros), untouched
    u1 = c.step(y, ref)
    x1 = c.state()
    assert c.last_status == 0 and u1.any()
    for value, where in ((math.inf, 0), (-math.inf, 5), (math.nan, 11)):
        yy, rr = y.copy(), ref.copy()
        (yy if where < 8 else rr)[where % 8 if where < 8 else where] = value
        u = c.step(yy, rr)
        assert c.last_status & NONFINITE
        assert np.array_equal(u, u1) and np.array_equal(c.state(), x1)


def test_a_result_that_overflows_is_not_committed(tmp_path):
    """Huge but finite inputs whose products overflow: the state stays finite and untouched."""
    _, _, c = _controller(tmp_path)
    y, ref = _hover()
    c.step(y, ref)
    x = c.state()
    huge = y.copy()
    huge[4] = 1e300  # dz: s1 ~ 1e300, s1 * w1 overflows
    u = c.step(huge, ref)
    assert c.last_status & NONFINITE
    assert np.all(np.isfinite(c.state())) and np.array_equal(c.state(), x)
    assert np.all(np.isfinite(u))


def test_the_tilt_floor_clamps_near_a_right_angle_and_says_so(tmp_path):
    cfg, _, c = _controller(tmp_path, **{"guards.cos_floor": 0.2})
    y, ref = _hover()
    c.step(y, ref)
    assert c.last_status == 0
    y[1] = math.pi / 2 - 1e-9  # cos(phi) ~ 0: U1 would be ~1e12
    c.initialize()
    u = c.step(y, ref)
    assert c.last_status == TILT_FLOOR
    c_off = _controller(tmp_path / "off", **OFF)[2]
    u_off = c_off.step(y, ref)
    tilt = math.cos(y[1]) * math.cos(y[2])
    assert u[0] == pytest.approx(u_off[0] * tilt / 0.2, rel=1e-9)
    assert abs(u_off[0]) > 1e9 and abs(u[0]) < 1e5


def test_command_limits_clamp_and_say_so(tmp_path):
    cfg, program, c = _controller(tmp_path, **LIMITS)
    y, ref = _hover()
    u = c.step(y, ref)  # U1 = k1 s1 / tilt ~ 1000 N: clamped
    assert c.last_status == SATURATED and u[0] == 60.0
    a = step_agreement(program, c, n=3000, seed=4)  # the reference clamps the same way
    assert a.passed, a
    _, _, free = _controller(tmp_path / "free")
    assert free.step(y, ref)[0] > 60.0


def test_every_guard_off_is_exactly_the_papers_law(tmp_path):
    cfg = make_config(**OFF)
    _, files = pipeline.generate(cfg)
    body = files["asmc.c"].split("asmc_step(asmc_state *state")[1]
    for word in ("isfinite", "cos_floor", "status |=", "state->held", "next.", "cmd."):
        assert word not in body, word
    # and it computes the independent transcription of eqs. (17)-(42)
    from paper_numpy import asmc_step

    program, c = pipeline.c_controller(cfg, tmp_path)
    y, ref, x = random_samples(500, 12, seed=3)
    U, beta, delta = asmc_step(
        cfg.params, cfg.vehicle.g, cfg.sample_time, y, ref, x[:, :8], x[:, 8:]
    )
    for k in range(len(y)):
        c.set_state(x[k])
        np.testing.assert_allclose(c.step(y[k], ref[k]), U[k], rtol=1e-12, atol=1e-9)


def test_status_bits_are_named_in_the_header():
    _, files = pipeline.generate(make_config())
    h = files["asmc.h"]
    for name, value in (("NONFINITE", 1), ("TILT_FLOOR", 2), ("SATURATED", 4)):
        assert re.search(rf"#define ASMC_STATUS_{name} {value}u /\* .+ \*/", h), name


# --- design checks ---------------------------------------------------------------------------


def test_the_papers_gains_at_200_hz_are_refused_naming_the_altitude_k(tmp_path):
    bad = tmp_path / "p200.toml"
    text = DEFAULT_TOML.read_text()
    bad.write_text(text.replace("sample_time = 0.001 ", "sample_time = 0.005 "))
    out = tmp_path / "out"
    proc = run_cli("generate", bad, "-o", out)
    assert proc.returncode == 2 and not out.exists()
    msg = proc.stderr.strip()
    assert len(msg.splitlines()) == 1
    assert f"{bad}: asmc.k[0]: altitude channel diverges at sample_time = 0.005 s" in msg
    assert "1 - 0.005*1000/2.33 = -1.15" in msg and "k[0] < 932" in msg and "0.00466 s" in msg


def test_strict_false_warns_and_generates(tmp_path):
    cfg = make_config(sample_time=0.005, strict=False)
    warnings = []
    _, files = pipeline.generate(cfg, warn=warnings.append)
    assert files and len(warnings) == 1 and "asmc.k[0]" in warnings[0]


@pytest.mark.parametrize(
    "changes,key",
    [
        ({"sample_time": 0.05, "asmc.k": [10, 20, 20, 20]}, "asmc.k[1]"),  # 0.05*20/0.4 = 2.5
        (
            {"sample_time": 0.1, "asmc.k": [1, 0.1, 0.1, 1], "asmc.c": [1, 25, 1, 1]},
            "asmc.c[1]",
        ),  # c Ts = 2.5
        (
            {"law": "adrc", "sample_time": 0.02, "adrc.omega_c": [1.554, 120, 6.215, 6.215]},
            "adrc.omega_c[1]",
        ),
    ],
)
def test_other_unstable_designs_are_refused(changes, key):
    with pytest.raises(UserError, match=re.escape(key)):
        pipeline.generate(make_config(**changes))


def test_shipped_and_default_designs_pass_their_checks():
    for law in laws.LAWS:
        assert laws.check(make_config(law=law)) == []


def test_a_reaching_law_on_the_edge_of_stability_is_refused():
    """Ts k1/beta1 = 0.001 * 4660 / 2.33 = 2 exactly: the sampled sliding dynamics 1 - 2 = -1
    oscillate without contracting, which is not stability; just below the edge is accepted."""
    assert 0.001 * 4660.0 / 2.33 == 2.0
    with pytest.raises(UserError, match=re.escape("asmc.k[0]")):
        pipeline.generate(make_config(**{"asmc.k": [4660.0, 20, 20, 1000]}))
    assert laws.check(make_config(**{"asmc.k": [4659.0, 20, 20, 1000]})) == []


def test_a_sliding_surface_on_the_edge_of_stability_is_refused():
    """Ts c2 = 0.001 * 2000 = 2 exactly: on the surface the error is multiplied by 1 - Ts c2 = -1
    every step, an oscillation that never decays; just below the edge it contracts."""
    assert 0.001 * 2000.0 == 2.0
    (finding,) = laws.check(make_config(**{"asmc.c": [1, 2000.0, 4, 4]}))
    assert finding.key == "asmc.c[1]" and finding.severity == "error"
    assert "contracts by 1 - Ts*c2 = -1 per step" in finding.message
    assert laws.check(make_config(**{"asmc.c": [1, 1999.0, 4, 4]})) == []

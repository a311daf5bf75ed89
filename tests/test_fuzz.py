"""A bounded fuzzing run of every law's step and of the firmware's parsers under ASan and UBSan
(`make fuzz` runs 10^6 inputs each); and the fuzzer can fail."""

import numpy as np
import pytest

from asmcgen import fuzzing, pipeline

import paper_numpy
from conftest import make_config

ITERATIONS = 20_000


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


@pytest.mark.parametrize("cfg", fuzzing.configurations(), ids=lambda c: c.name)
def test_steps_survive_hostile_inputs(work, cfg):
    o = fuzzing.fuzz_law(cfg, ITERATIONS, seed=7, work=work)
    assert o.passed, o.detail
    steps, held = (int(x) for x in o.detail.split()[1::2])
    assert steps == ITERATIONS and 0 < held < ITERATIONS  # hostile steps were caught


def test_firmware_input_handling_survives_garbage(work):
    o = fuzzing.fuzz_firmware(ITERATIONS, seed=7, work=work)
    assert o.passed, o.detail


def test_without_its_guard_a_step_is_caught_going_non_finite(work):
    """The check is real: the same fuzzer fails the paper's law with the guard off."""
    o = fuzzing.fuzz_law(make_config(name="unguarded"), 2000, seed=7, work=work, guard=False)
    assert not o.passed and "non-finite state or command" in o.detail


def test_fuzz_takes_a_configuration(tmp_path):
    """`asmcgen fuzz CONFIG` fuzzes that configuration's step alone."""
    from conftest import DEFAULT_TOML, run_cli

    path = tmp_path / "mine.toml"
    path.write_text(
        DEFAULT_TOML.read_text()
        .replace('name = "asmc"', 'name = "mine"')
        .replace('precision = "double"', 'precision = "float"')
    )
    proc = run_cli("fuzz", path, "--iterations", "2000")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    results = [line for line in proc.stdout.splitlines() if line.startswith(("ok", "FAIL"))]
    assert results == [next(r for r in results if "mine step (asmc, float)" in r)]
    assert proc.stdout.rstrip().endswith("fuzzing passed")


def test_the_two_reproductions_are_caught(work):
    o = fuzzing.replay_reproductions(work)
    assert o.passed, o.detail


FLT_MAX = float(np.finfo(np.float32).max)


@pytest.mark.parametrize("seed", [3, 11])
def test_no_clamp_or_projection_hides_an_overflow(work, seed):
    """Property, over random float command limits and projection bounds and inputs of every
    magnitude: where the paper's law (its independent numpy form, in double) gives a raw command
    or estimate beyond the float range, the C step must report NONFINITE, hold the command and
    leave the state; where every raw value is far inside it, the step must commit the clamped
    and projected values."""
    rng = np.random.default_rng(seed)
    lo = -rng.uniform(1, 50, 4)
    hi = rng.uniform(1, 50, 4)
    lo[0] = 0.0
    bmin = -rng.uniform(1, 100, 8)
    bmax = rng.uniform(1, 100, 8)
    dmax = rng.uniform(1, 100, 4)
    cfg = make_config(
        name=f"prop{seed}",
        precision="float",
        strict=False,
        **{
            "guards.u_min": lo.tolist(),
            "guards.u_max": hi.tolist(),
            "asmc.beta_min": bmin.tolist(),
            "asmc.beta_max": bmax.tolist(),
            "asmc.delta_max": dmax.tolist(),
        },
    )
    program, c = pipeline.c_controller(cfg, work / f"prop{seed}")
    p = cfg.params
    caught = committed = 0
    for _ in range(400):
        y = rng.normal(0, 0.1, 8)
        ref = rng.choice([-1, 1], 12) * 10 ** rng.uniform(-2, 37, 12)
        ref[rng.random(12) < 0.5] = 0.0
        c.initialize()
        x0 = c.state().copy()
        beta, delta = x0[:8][None], x0[8:12][None]
        y32 = y.astype(np.float32).astype(float)
        ref32 = ref.astype(np.float32).astype(float)
        with np.errstate(all="ignore"):
            U, b, d = paper_numpy.asmc_step(
                p,
                cfg.vehicle.g,
                cfg.sample_time,
                y32[None],
                ref32[None],
                beta,
                delta,
                cfg.guards.cos_floor,
            )
        raw = np.abs(np.concatenate([U[0], b[0], d[0]]))
        u = c.step(y, ref)
        status = c.last_status
        if not np.all(raw < 1e30):
            if np.any(~np.isfinite(raw)) or np.any(raw > 2 * FLT_MAX):
                caught += 1
                assert status & 1, (ref, raw.max(), status)
                assert np.array_equal(c.state(), x0) and np.all(u == 0)
            continue
        committed += 1
        assert not status & 1, (ref, raw.max())
        np.testing.assert_allclose(u, np.clip(U[0], lo, hi), rtol=1e-3, atol=1e-3)
        np.testing.assert_allclose(c.state()[:8], np.clip(b[0], bmin, bmax), rtol=1e-3, atol=1e-3)
    assert caught > 20 and committed > 20, (caught, committed)

"""A bounded fuzzing run of every law's step and of the firmware's parsers under ASan and UBSan
(`make fuzz` runs 10^6 inputs each); and the fuzzer can fail."""

import pytest

from asmcgen import fuzzing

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
    assert steps == ITERATIONS and 0 < held < ITERATIONS    # hostile steps were caught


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
    path.write_text(DEFAULT_TOML.read_text().replace('name = "asmc"', 'name = "mine"')
                    .replace('precision = "double"', 'precision = "float"'))
    proc = run_cli("fuzz", path, "--iterations", "2000")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    results = [line for line in proc.stdout.splitlines() if line.startswith(("ok", "FAIL"))]
    assert results == [next(r for r in results if "mine step (asmc, float)" in r)]
    assert proc.stdout.rstrip().endswith("fuzzing passed")

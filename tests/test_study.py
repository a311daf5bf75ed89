"""`asmcgen paper`: the study runs end to end, every figure and table is written, the report's
numbers recompute from its CSVs, and the runs behave as the theory of each loop predicts."""

import numpy as np
import pytest

from asmcgen import study
from asmcgen.laws import hover, lqr
from asmcgen.laws.base import MEASUREMENT_FIELDS
from asmcgen.sim import SCENARIOS

from conftest import make_config, run_cli

WINDOW = SCENARIOS["paper"].window


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "out"
    proc = run_cli("paper", "-o", out, "--seed", "3")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out, proc


def _table(report: str) -> list[list[str]]:
    section = report.split("## Metrics", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ")]
    return [[c.strip() for c in r.strip("|").split("|")] for r in rows[1:]]  # without the header


def test_every_file_is_written(paper):
    out, proc = paper
    names = {p.name for p in out.iterdir()}
    assert names == ({f"{e}-{c}.csv" for e, c in study.RUNS} | {n for n, _ in study.FIGURES}
                     | {"report.md"})
    for name, _ in study.FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name
    assert f"[{len(study.RUNS)}/{len(study.RUNS)}]" in proc.stderr   # progress was shown


def test_report_numbers_recompute_from_the_csvs(paper):
    out, _ = paper
    report = (out / "report.md").read_text()
    table = _table(report)
    assert len(table) == len(study.RUNS) * 4
    metrics = {}
    for experiment, controller in study.RUNS:
        key = f"{experiment}-{controller}"
        metrics[key] = study.metrics_of(study.read_csv(out / f"{key}.csv"), WINDOW)
        rows = study.table_rows(key, study.LABELS[controller], metrics[key])
        assert rows == [r for r in table if r[0] == key]
    verdicts = study.claims(metrics, WINDOW)
    assert len(verdicts) == 6
    for c in verdicts:
        assert f"- **{c.verdict.capitalize()}:** {c.text} {c.evidence}" in report


def test_noise_is_the_documented_seeded_gaussian_and_common_to_all_controllers(paper):
    out, _ = paper
    nominal = study.read_csv(out / "nominal-asmc.csv")
    assert not any(k.startswith("meas.") for k in nominal)
    noises = []
    for c in ("asmc", "lqr", "adrc"):
        cols = study.read_csv(out / f"noise-{c}.csv")
        n = np.stack([cols[f"meas.{f}"] - cols[f"x.{f}"] for f in MEASUREMENT_FIELDS], axis=1)
        noises.append(n)
    for n in noises[1:]:
        np.testing.assert_allclose(n, noises[0], atol=1e-12)
    sigma = noises[0].std(axis=0)
    expected = [study.NOISE_SIGMA[f] for f in MEASUREMENT_FIELDS]
    np.testing.assert_allclose(sigma, expected, rtol=0.03)     # 20001 samples: ~0.5 % sampling
    assert np.abs(noises[0].mean(axis=0) / expected).max() < 0.05
    np.testing.assert_allclose(noises[0], study.measurement_noise(20000, 3), atol=1e-12)


def test_asmc_holds_the_paper_bounds_and_lqr_follows_its_linear_theory(paper):
    """ASMC's nominal run stays within the scenario's bounds. The LQR loop is linear about hover,
    so its steady oscillation under d = sin(t) is |1 / (s^2 + (a + b Kd) s + b Kp)| at s = j."""
    out, _ = paper
    m = study.metrics_of(study.read_csv(out / "nominal-asmc.csv"), WINDOW)
    for axis, bound in zip(hover.AXES, SCENARIOS["paper"].bounds):
        assert m[axis][0].steady_state_error <= bound
    m = study.metrics_of(study.read_csv(out / "nominal-lqr.csv"), WINDOW)
    cfg = make_config(law="lqr")
    for ch, g in zip(hover.channels(cfg.vehicle), lqr.design(cfg)):
        amplitude = 1 / abs(-1 + 1j * (ch.a + ch.b * g.kd) + ch.b * g.kp)
        assert m[ch.axis][0].steady_state_error == pytest.approx(amplitude, rel=0.01), ch.axis


def test_sign_chatters_more_than_sat(paper):
    out, _ = paper
    sat = study.metrics_of(study.read_csv(out / "nominal-asmc.csv"), WINDOW)
    sgn = study.metrics_of(study.read_csv(out / "sign-asmc_sign.csv"), WINDOW)
    for axis in ("phi", "theta"):
        assert sgn[axis][1].chattering > 5 * sat[axis][1].chattering


def test_a_bad_configuration_writes_nothing(tmp_path):
    proc = run_cli("paper", tmp_path / "missing.toml", "-o", tmp_path / "out")
    assert proc.returncode == 2 and "missing.toml" in proc.stderr
    assert not (tmp_path / "out").exists()

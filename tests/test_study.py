"""`asmcgen paper --quick`: the study runs end to end, every figure and table is written, the
report's numbers recompute from its CSVs, the fronts are monotone where theory says, the matched
points match, and the runs behave as the theory of each loop predicts."""

import numpy as np
import pytest

from asmcgen import fronts, study
from asmcgen.config import shipped_config_path
from asmcgen.laws import hover, lqr
from asmcgen.laws.base import MEASUREMENT_FIELDS
from asmcgen.sim import SCENARIOS

from conftest import make_config, run_cli

WINDOW = SCENARIOS["paper"].window


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "out"
    proc = run_cli("paper", "--quick", "-o", out, "--seed", "3")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out, proc


def _table(report: str) -> list[list[str]]:
    section = report.split("## Metrics", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| ")]
    return [[c.strip() for c in r.strip("|").split("|")] for r in rows[1:]]  # without the header


def test_every_file_is_written(paper):
    out, proc = paper
    names = {p.name for p in out.iterdir()}
    assert names == (
        {f"{e}-{c}.csv" for e, c in study.RUNS}
        | {n for n, _ in study.FIGURES}
        | {"report.md", "fronts.csv", "matched.csv", ".asmcgen-output"}
    )
    for name, _ in study.FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name
    assert f"[{len(study.RUNS)}/{len(study.RUNS)}]" in proc.stderr  # progress was shown
    assert "fronts: " in proc.stderr and "matched in" in proc.stderr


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
    for tuning, (where, _, _) in study.TUNINGS.items():
        verdicts = study.claims(metrics, WINDOW, tuning)
        assert len(verdicts) == (6 if tuning == "bandwidth" else 5)  # none on a matched number
        section = report.split(f"### {where[0].upper()}{where[1:]}\n", 1)[1].split("###")[0]
        for c in verdicts:
            assert f"- **{c.verdict.capitalize()}:** {c.text} {c.evidence}" in section
            assert "matched" in c.text or tuning == "bandwidth"
    for c in (study.sat_claim(metrics, WINDOW), study.offset_claim(metrics, WINDOW)):
        assert f"- **{c.verdict.capitalize()}:** {c.text} {c.evidence}" in report
    # the fronts' and the matched points' tables, from their CSVs
    front = fronts.read_front_csv(out / "fronts.csv")
    for row in study.front_table(front):
        assert "| " + " | ".join(row) + " |" in report
    asmc, *matched = fronts.read_front_csv(out / "matched.csv")
    base = study.laws.load_config()
    for row in study.match_table(matched, asmc, base):
        assert "| " + " | ".join(row) + " |" in report
    # the matched rows are the runs: the same configuration flown again in the same loop
    for r in matched:
        for i, axis in enumerate(hover.AXES):
            assert metrics[f"nominal-{r['name']}"][axis][0].steady_state_error == pytest.approx(
                r[f"max_e_{axis}"], rel=1e-12
            )
            assert metrics[f"noise-{r['name']}"][axis][1].chattering == pytest.approx(
                r[f"tv_U{i + 1}"], rel=1e-12
            )


def test_matched_points_match_asmc_per_channel(paper):
    """At matched effort the total variation under noise, at matched tracking the max |e| under
    sin(t), each within 10 % of ASMC's at the paper's gains, in every channel."""
    out, _ = paper
    asmc, *matched = fronts.read_front_csv(out / "matched.csv")
    kinds = {r["name"]: r["quantity"] for r in matched}
    assert kinds == {
        "lqr": "tv",
        "adrc": "tv",
        "lqr_int": "tv",
        "lqr_trk": "max_e",
        "adrc_trk": "max_e",
        "lqr_bw": "bandwidth",
        "adrc_bw": "bandwidth",
    }
    m = {
        k: study.metrics_of(study.read_csv(out / f"noise-{k}.csv"), WINDOW)
        for k in ("asmc", "lqr", "adrc", "lqr_int")
    }
    for r in matched:
        for i, axis in enumerate(hover.AXES):
            assert r[f"reached_{axis}"] == 1.0  # on the front, not its closest end
            if r["quantity"] == "tv":
                assert r[f"tv_U{i + 1}"] == pytest.approx(asmc[f"tv_U{i + 1}"], rel=0.10)
                # and in the run's CSV, against ASMC's noisy run
                assert m[r["name"]][axis][1].chattering == pytest.approx(
                    m["asmc"][axis][1].chattering, rel=0.10
                )
            elif r["quantity"] == "max_e":
                assert r[f"max_e_{axis}"] == pytest.approx(asmc[f"max_e_{axis}"], rel=0.10)


def test_fronts_are_monotone_where_theory_says(paper):
    """Where the hover linearization holds (every angle within 0.1 rad of its reference), a
    linear loop with a larger bandwidth (LQR, with and without integral action, and ADRC) has a
    smaller sensitivity at 1 rad/s and a larger noise gain: less error under sin(t), more effort
    under noise, in every channel, within 5 %. So does ASMC with a thinner boundary layer (the
    gain inside it, (k + delta) / Phi, grows). Not ASMC's k: delta_hat * sat(s / Phi) is a
    second, adaptive gain, and the report shows that front as it is."""
    out, _ = paper
    rows = fronts.read_front_csv(out / "fronts.csv")
    for name in ("lqr", "lqr_int", "adrc", "asmc_phi"):
        knob = fronts.KNOBS[name]
        pts = sorted(
            (
                r
                for r in rows
                if r["knob"] == name
                and r["stable"]
                and max(r[f"max_e_{a}"] for a in hover.AXES[1:]) < 0.1
            ),
            key=lambda r: knob.aggressive * r["scale_z"],
        )
        assert len(pts) >= 3, name
        for i, axis in enumerate(hover.AXES):
            e = np.array([r[f"max_e_{axis}"] for r in pts])
            tv = np.array([r[f"tv_U{i + 1}"] for r in pts])
            assert np.all(e[1:] <= 1.05 * e[:-1]), (name, axis, e)
            assert np.all(tv[1:] >= 0.95 * tv[:-1]), (name, axis, tv)
        assert pts[-1]["max_e_phi"] < pts[0]["max_e_phi"] and pts[-1]["tv_U2"] > pts[0]["tv_U2"]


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
    np.testing.assert_allclose(sigma, expected, rtol=0.03)  # 20001 samples: ~0.5 % sampling
    assert np.abs(noises[0].mean(axis=0) / expected).max() < 0.05
    np.testing.assert_allclose(noises[0], study.measurement_noise(20000, 3), atol=1e-12)


def test_asmc_holds_the_paper_bounds_and_lqr_follows_its_linear_theory(paper):
    """ASMC's nominal run stays within the scenario's bounds. The LQR loop is linear about hover,
    so its steady oscillation under d = sin(t) is |1 / (s^2 + (a + b Kd) s + b Kp)| at s = j,
    and under a constant d = 1 its offset is 1 / (b Kp): for the bandwidth rule and for the
    matched point alike. With integral action the offset goes."""
    out, _ = paper
    m = study.metrics_of(study.read_csv(out / "nominal-asmc.csv"), WINDOW)
    for axis, bound in zip(hover.AXES, SCENARIOS["paper"].bounds):
        assert m[axis][0].steady_state_error <= bound
    _, *matched = fronts.read_front_csv(out / "matched.csv")
    scales = {r["name"]: [r[f"scale_{a}"] for a in hover.AXES] for r in matched}
    base = study.laws.load_config()
    for run in ("lqr_bw", "lqr"):
        cfg = fronts.KNOBS["lqr"].config(base, scales[run])
        m = study.metrics_of(study.read_csv(out / f"nominal-{run}.csv"), WINDOW)
        for ch, g in zip(hover.channels(cfg.vehicle), lqr.design(cfg)):
            amplitude = 1 / abs(-1 + 1j * (ch.a + ch.b * g.kd) + ch.b * g.kp)
            assert m[ch.axis][0].steady_state_error == pytest.approx(amplitude, rel=0.01), ch.axis
    assert make_config(law="lqr").params == fronts.KNOBS["lqr"].config(base, 1.0).params
    offset = study.metrics_of(study.read_csv(out / "offset-lqr.csv"), WINDOW)
    integral = study.metrics_of(study.read_csv(out / "offset-lqr_int.csv"), WINDOW)
    cfg = fronts.KNOBS["lqr"].config(base, scales["lqr"])
    for ch, g in zip(hover.channels(cfg.vehicle), lqr.design(cfg)):
        assert offset[ch.axis][0].steady_state_error == pytest.approx(1 / (ch.b * g.kp), rel=0.02)
        kept = offset[ch.axis][0].steady_state_error
        assert integral[ch.axis][0].steady_state_error < 1e-3 * kept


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


def test_an_unstable_asmc_design_is_refused_before_any_sweep(tmp_path):
    """k1 = 5000 at 1 kHz: Ts k1 / m = 2.15 > 2, the sampled reaching dynamics diverge."""
    bad = tmp_path / "bad.toml"
    bad.write_text(
        shipped_config_path("asmc")
        .read_text()
        .replace("k = [1000, 20, 20, 1000]", "k = [5000, 20, 20, 1000]")
    )
    proc = run_cli("paper", bad, "--quick", "-o", tmp_path / "out")
    assert proc.returncode == 2 and "asmc.k[0]" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) <= 2  # the progress line, then the error
    assert not (tmp_path / "out").exists()

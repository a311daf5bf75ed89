"""Section 4.1 flown with the generated C controller: tracking bounds, CSV and figures."""

import csv

import numpy as np
import pytest

from asmcgen.plants import PLANTS
from asmcgen.sim import SCENARIOS, make_plant, simulate

from conftest import run_cli


@pytest.mark.parametrize("plant", PLANTS.names())
def test_paper_scenario_tracks_within_bounds_with_the_c_controller(compiled, plant):
    cfg, program, c = compiled("double", "sat")
    sc = SCENARIOS["paper"]
    tr = simulate(c, make_plant(cfg, sc, plant), sc, cfg.sample_time, program.state_names())
    err = tr.max_tracking_error((10.0, 20.0))
    assert err[0] <= 0.02, err  # |e_z| <= 0.02 m
    assert np.all(err[1:] <= 0.01), err  # |e_phi|, |e_theta|, |e_psi| <= 0.01 rad
    # The estimate of beta1 = m settles near the true mass (Fig. 3), though Remark 4 promises no
    # convergence in general.
    assert abs(tr.estimates[-1, 0] - cfg.vehicle.m) < 0.3


def test_simulate_writes_csv_and_figures(tmp_path):
    out = tmp_path / "sim"
    proc = run_cli("simulate", "--scenario", "paper", "-o", out)
    assert proc.returncode == 0, proc.stderr
    names = sorted(p.name for p in out.iterdir() if p.name != ".asmcgen-output")
    assert names == [
        "fig3_beta_estimates.png",
        "fig4_delta_estimates.png",
        "fig5_commands.png",
        "fig6_tracking.png",
        "paper.csv",
    ]
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    with open(out / "paper.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 20001
    assert {"t", "x.z", "u.U1", "est.beta1_hat", "est.delta4_hat", "ref.psi"} <= set(rows[0])
    last = rows[-1]
    assert float(last["t"]) == pytest.approx(20.0)
    assert abs(float(last["x.z"]) - 8.0) < 0.02
    assert "max |e_z|" in proc.stdout

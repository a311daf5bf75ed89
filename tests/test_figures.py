"""The figures: tracking errors on their own axes, commands zoomed past the initial peak,
estimates with units and nominal values, one IAE axis per channel."""

import matplotlib.pyplot as plt
import numpy as np

from asmcgen import plots
from asmcgen.laws.base import REFERENCE_FIELDS
from asmcgen.sim import Trajectory

from conftest import make_config


def _trajectory():
    t = np.linspace(0, 20, 2001)
    ref = np.zeros((t.size, len(REFERENCE_FIELDS)))
    ref[:, :4] = (8.0, 0.5, 0.5, 0.5)
    y = np.zeros((t.size, 8))
    y[:, :4] = ref[:, :4] * (1 - np.exp(-3 * t))[:, None] + 1e-3 * np.sin(t)[:, None]
    u = np.tile([30.0, 1.0, 1.0, 1.0], (t.size, 1))
    u[0] = (8000.0, 40.0, 40.0, 2000.0)  # the step's initial peak
    names = tuple(f"beta{i}_hat" for i in range(1, 9)) + tuple(f"delta{i}_hat" for i in range(1, 5))
    return Trajectory(
        t,
        np.zeros((t.size, 8)),
        y,
        ref,
        u,
        np.ones((t.size, 12)),
        ("z", "dz", "phi", "dphi", "theta", "dtheta", "psi", "dpsi"),
        names,
    )


def _axes(monkeypatch):
    """The figures' axes, kept instead of closed."""
    seen = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: seen.append(fig) or path)
    return seen


def test_tracking_errors_have_their_own_axes_fitted_to_the_errors(monkeypatch, tmp_path):
    seen = _axes(monkeypatch)
    plots.tracking_figure({"run": _trajectory()}, "t", tmp_path / "f.png")
    axes = seen[0].axes
    assert len(axes) == 8
    e_z = axes[4]
    assert "error e_z" in e_z.get_title()
    lo, hi = e_z.get_ylim()
    assert hi - lo < 0.05  # millimetres, not the 8 m of the step
    plt.close("all")


def test_commands_and_estimates(monkeypatch, tmp_path):
    seen = _axes(monkeypatch)
    tr = _trajectory()
    plots.paper_figures(tr, tmp_path, "run", make_config().vehicle)
    beta, delta, commands = seen[0], seen[1], seen[2]
    assert "[kg]" in beta.axes[0].get_title() and "[N]" in delta.axes[0].get_title()
    assert any("nominal 2.33" in t.get_text() for t in beta.axes[0].get_legend().get_texts())
    assert commands.axes[0].get_ylim()[1] < 100  # zoomed past the 8000 N peak
    assert "peak |U| 8000" in commands.axes[0].get_title()
    plt.close("all")


def test_each_iae_histogram_has_its_own_axis(monkeypatch, tmp_path):
    seen = _axes(monkeypatch)
    rng = np.random.default_rng(1)
    iae = np.c_[rng.uniform(7, 9, 50), rng.uniform(0.1, 0.3, (50, 3))]
    ok = np.ones(50, bool)
    plots.montecarlo_figures(iae, ok, ~ok, {}, tmp_path)
    hist = seen[1].axes
    assert hist[0].get_xlim()[0] > 5 and hist[1].get_xlim()[1] < 1
    plt.close("all")

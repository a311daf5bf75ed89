"""The figures: tracking errors on their own axes, commands zoomed past the initial peak,
estimates with units and nominal values, one IAE axis per channel."""

import matplotlib.pyplot as plt
import numpy as np
import pytest

from asmcgen import plots, study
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


def _hlines(ax):
    """y of every horizontal line drawn on `ax` (both ends at the same height), by label."""
    return {
        ln.get_label(): float(ln.get_ydata()[0])
        for ln in ax.get_lines()
        if len(set(map(float, ln.get_ydata()))) == 1 and ln.get_label() != "estimate"
    }


def _inside(ax, *ys):
    lo, hi = ax.get_ylim()
    return all(lo <= y <= hi for y in ys)


def test_tracking_errors_show_the_scenarios_bounds_over_its_window(monkeypatch, tmp_path):
    seen = _axes(monkeypatch)
    bounds, window = (0.02, 0.01, 0.015, 0.005), (10.0, 20.0)
    plots.tracking_figure({"run": _trajectory()}, "t", tmp_path / "f.png", bounds, window)
    errors = seen[0].axes[4:]
    for ax, b in zip(errors, bounds):
        lines = [ln for ln in ax.get_lines() if ln.get_color() == "tab:red"]
        assert sorted(float(ln.get_ydata()[0]) for ln in lines) == [-b, b]
        for ln in lines:
            assert list(ln.get_xdata()) == [10.0, 20.0] and len(set(ln.get_ydata())) == 1
        assert _inside(ax, -b, b)
    assert "bound +-0.02" in [t.get_text() for t in errors[0].get_legend().get_texts()]
    plt.close("all")


def test_commands_show_their_limits(monkeypatch, tmp_path):
    seen = _axes(monkeypatch)
    limits = ((0.0, -24.0, -24.0, -2.5), (48.0, 24.0, 24.0, 2.5))
    plots.commands_figure({"run": _trajectory()}, "t", tmp_path / "c.png", None, 0.5, limits)
    for i, ax in enumerate(seen[0].axes):
        ys = sorted(_hlines(ax).values())
        assert ys == sorted([limits[0][i], limits[1][i]]), (i, ys)
        assert _inside(ax, limits[0][i], limits[1][i])
        assert f"limits [{limits[0][i]:g}, {limits[1][i]:g}]" in ax.get_title()
    plt.close("all")


def test_estimates_show_the_nominal_vehicle_and_the_projection_with_units(monkeypatch, tmp_path):
    """Table 1 (m = 2.33 kg, kz = 0.012, L = 0.4 m, Jx = Jy = 0.16, Jz = 0.32 kg m^2, f = 0.05 m)
    gives beta1..beta8 of Sec. 3; the projection's lines are the configured bounds."""
    seen = _axes(monkeypatch)
    tr = _trajectory()
    nominal = (2.33, 0.012, 0.4, -0.4, 0.4, 0.4, 6.4, 0.0)
    params = {
        "beta_min": [1.0, 0.0, 0.2, -1.0, 0.2, -1.0, 3.0, -0.5],
        "beta_max": [4.0, 0.1, 0.8, 1.0, 0.8, 1.0, 9.0, 0.5],
        "delta_max": [3.0, 2.0, 2.0, 5.0],
    }
    bounds = plots.projection_bounds(params)
    vehicle = make_config().vehicle
    plots.estimates_figure(tr, "beta", "b", tmp_path / "b.png", vehicle, bounds)
    plots.estimates_figure(tr, "delta", "d", tmp_path / "d.png", vehicle, bounds)
    beta, delta = seen
    units = ["kg", "N s/m"] + ["kg m"] * 6
    for i, ax in enumerate(beta.axes):
        lines = _hlines(ax)
        nominal_lines = [y for label, y in lines.items() if label.startswith("nominal")]
        assert nominal_lines == [pytest.approx(nominal[i], abs=1e-12)], (i, lines)
        red = sorted(
            float(ln.get_ydata()[0]) for ln in ax.get_lines() if ln.get_color() == "tab:red"
        )
        assert red == [params["beta_min"][i], params["beta_max"][i]]
        assert ax.get_title().endswith(f"[{units[i]}]")
        assert any(t.get_text().endswith(units[i]) for t in ax.get_legend().get_texts())
    for i, ax in enumerate(delta.axes):
        assert sorted(_hlines(ax).values()) == [0.0, params["delta_max"][i]]
        assert ax.get_title().endswith("[N]")
    plt.close("all")


def test_the_studys_estimates_show_the_nominal_vehicle(monkeypatch, tmp_path):
    """`asmcgen paper`'s Figs. 3 and 4 draw beta0 of CONFIG's nominal vehicle (Table 1 for the
    shipped asmc.toml, which has no projection)."""
    seen = _axes(monkeypatch)
    study.estimate_figures(make_config(), _trajectory(), tmp_path)
    beta = seen[0]
    got = [
        next(y for label, y in _hlines(ax).items() if label.startswith("nominal"))
        for ax in beta.axes
    ]
    np.testing.assert_allclose(got, (2.33, 0.012, 0.4, -0.4, 0.4, 0.4, 6.4, 0.0), atol=1e-12)
    plt.close("all")

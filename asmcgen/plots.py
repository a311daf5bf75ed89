"""Figures of closed-loop runs, laid out like the paper's Figs. 3-8."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")  # files only: no display on the machines this runs on
import matplotlib.pyplot as plt  # noqa: E402

from .config import Vehicle  # noqa: E402
from .sim import Trajectory  # noqa: E402
from .tune import lumped  # noqa: E402

AXES = (("z", "m"), ("phi", "rad"), ("theta", "rad"), ("psi", "rad"))
# The units of the estimates (Sec. 3): beta1 = m, beta2 = kz, beta3..beta8 inertias over a
# length; the disturbance bounds are forces, d~ = beta * d (NOTES.md).
ESTIMATE_UNITS = {
    "beta1_hat": "kg",
    "beta2_hat": "N s/m",
    **{f"beta{i}_hat": "kg m" for i in range(3, 9)},
    **{f"delta{i}_hat": "N" for i in range(1, 5)},
}


def _grid(n: int, title: str, sharex: bool = True):
    cols = 2 if n <= 4 else 4
    rows = (n + cols - 1) // cols
    fig, axs = plt.subplots(
        rows, cols, figsize=(4.2 * cols, 2.6 * rows), sharex=sharex, squeeze=False
    )
    fig.suptitle(title)
    return fig, axs.ravel()


def _fit(ax, values: np.ndarray) -> bool:
    """Fit the y axis to the finite values, with a margin; False (axis left alone) when there
    is nothing finite to fit or the range is too wide for a float axis."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not v.size:
        return False
    lo, hi = float(v.min()), float(v.max())
    scale = max(abs(lo), abs(hi), 1e-12)
    if scale > 1e300:
        return False
    pad = 0.1 * (hi - lo) + 1e-6 * scale
    ax.set_ylim(lo - pad, hi + pad)
    return True


def _save(fig, path: Path) -> Path:
    for ax in fig.axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def projection_bounds(params: Mapping[str, Any]) -> dict[str, tuple[float, float]]:
    """estimate name -> (lower, upper) of the ASMC section's opt-in projection: beta_min and
    beta_max of beta1..beta8, [0, delta_max] of delta1..delta4; {} where it is off."""
    out: dict[str, tuple[float, float]] = {}
    if params.get("beta_min") and params.get("beta_max"):
        for i, (lo, hi) in enumerate(zip(params["beta_min"], params["beta_max"]), 1):
            out[f"beta{i}_hat"] = (float(lo), float(hi))
    if params.get("delta_max"):
        for i, hi in enumerate(params["delta_max"], 1):
            out[f"delta{i}_hat"] = (0.0, float(hi))
    return out


def estimates_figure(
    tr: Trajectory,
    prefix: str,
    title: str,
    path: Path,
    vehicle: Vehicle | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
) -> Path:
    """Figs. 3 and 4: the estimates whose names start with `prefix`, in their units; with
    `vehicle`, the nominal beta each estimate of beta1..beta8 would approach (dashed; Remark 4:
    the estimates need not converge to them); with `bounds` (`projection_bounds`), the interval
    the projection keeps each estimate in (dotted)."""
    idx = [i for i, n in enumerate(tr.estimate_names) if n.startswith(prefix)]
    fig, axs = _grid(len(idx), title)
    nominal = dict(zip((f"beta{i}_hat" for i in range(1, 9)), lumped(vehicle))) if vehicle else {}
    bounds = bounds or {}
    for ax, i in zip(axs, idx):
        name = tr.estimate_names[i]
        unit = ESTIMATE_UNITS.get(name, "")
        ax.plot(tr.t, tr.estimates[:, i], label="estimate")
        if name in nominal:
            ax.axhline(
                nominal[name],
                color="k",
                ls="--",
                lw=1,
                label=f"nominal {nominal[name]:.4g} {unit}".rstrip(),
            )
        if name in bounds:
            lo, hi = bounds[name]
            ax.axhline(lo, color="tab:red", ls=":", lw=1, label=f"projection {lo:.4g}..{hi:.4g}")
            ax.axhline(hi, color="tab:red", ls=":", lw=1, label="_projection upper")
        if name in nominal or name in bounds:
            ax.legend(fontsize=7)
        ax.set_title(name.replace("_hat", " estimate") + (f" [{unit}]" if unit else ""), fontsize=9)
    for ax in axs[-min(len(idx), 4) :]:
        ax.set_xlabel("t [s]")
    return _save(fig, path)


# s: the command axes fit the signals from this time on (the initial peak is in the title), in
# `simulate` as in `paper`
COMMANDS_SCALE_AFTER = 0.5


def commands_figure(
    runs: dict[str, Trajectory],
    title: str,
    path: Path,
    window: tuple[float, float] | None = None,
    scale_after: float = 0.0,
    limits: tuple[tuple[float, ...], tuple[float, ...]] | None = None,
) -> Path:
    """Fig. 5: the control inputs U1..U4 of one or more runs, optionally over a time window.
    With `scale_after`, the axes fit the signals from that time on, so that the initial peak of
    a step (noted in the title) does not flatten the rest. With `limits` (guards.u_min, u_max),
    each command's limits as horizontal lines, inside the axis: how much of the rotors'
    authority a command uses is what they show."""
    fig, axs = _grid(4, title)
    for label, tr in runs.items():
        m = slice(None) if window is None else (tr.t >= window[0]) & (tr.t <= window[1])
        for i, ax in enumerate(axs):
            ax.plot(tr.t[m], tr.u[m, i], lw=0.8, label=label)
    have_limits = limits is not None and bool(limits[0]) and bool(limits[1])
    for i, ax in enumerate(axs):
        name = f"U{i + 1} [N]"
        edges: list[float] = []
        if have_limits:
            assert limits is not None
            edges = [float(limits[0][i]), float(limits[1][i])]
            ax.axhline(edges[0], color="tab:red", ls=":", lw=1, label=f"limits {edges[0]:.4g}")
            ax.axhline(edges[1], color="tab:red", ls=":", lw=1, label=f"_limit {edges[1]:.4g}")
            name += f", limits [{edges[0]:.4g}, {edges[1]:.4g}]"
        if scale_after:
            late = np.concatenate([tr.u[tr.t >= scale_after, i] for tr in runs.values()])
            late = late[np.isfinite(late)]  # a diverged run leaves gaps, not a NaN axis
            peak = max(float(np.abs(tr.u[:, i]).max()) for tr in runs.values())
            _fit(ax, np.concatenate([late, edges]))
            name += f", axis from t = {scale_after:g} s (peak |U| {peak:.4g})"
        elif edges:
            every = np.concatenate([tr.u[:, i] for tr in runs.values()] + [np.array(edges)])
            _fit(ax, every)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("t [s]")
    if len(runs) > 1:
        axs[0].legend(fontsize=8)
    return _save(fig, path)


def tracking_figure(
    runs: dict[str, Trajectory],
    title: str,
    path: Path,
    bounds: tuple[float, ...] | None = None,
    window: tuple[float, float] | None = None,
) -> Path:
    """Figs. 6 and 8: altitude and attitude of one or more runs against the reference (top
    row), and the tracking errors e = x_d - x on their own axes (bottom row): an 8 m step and a
    millimetre error do not share a scale. With `bounds` (the scenario's, over its `window`,
    default the whole flight), +-bound as horizontal lines on each error axis, inside it."""
    fig, grid = plt.subplots(2, 4, figsize=(16.8, 5.6), sharex=True, squeeze=False)
    fig.suptitle(title)
    first = next(iter(runs.values()))
    for i, (name, unit) in enumerate(AXES):
        ax, ex = grid[0, i], grid[1, i]
        ax.plot(first.t, first.ref[:, i], "k--", lw=1, label="reference")
        for label, tr in runs.items():
            ax.plot(tr.t, tr.y[:, i], lw=1, label=label)
            ex.plot(tr.t, tr.tracking_error()[:, i], lw=0.8, label=label)
        ax.set_title(f"{name} [{unit}]", fontsize=9)
        ex.set_title(f"error e_{name} [{unit}]", fontsize=9)
        late = np.concatenate(
            [tr.tracking_error()[tr.t >= 0.25 * tr.t[-1], i] for tr in runs.values()]
        )
        if bounds is not None:
            b = float(bounds[i])
            span = window if window is not None else (float(first.t[0]), float(first.t[-1]))
            ex.plot(span, [b, b], color="tab:red", ls=":", lw=1, label=f"bound +-{b:g}")
            ex.plot(span, [-b, -b], color="tab:red", ls=":", lw=1, label="_bound lower")
            late = np.concatenate([late, [-b, b]])
        if _fit(ex, late):  # the initial step would flatten the rest: fit the last 3 quarters
            ex.set_title(
                f"error e_{name} [{unit}], axis from t = {0.25 * first.t[-1]:g} s", fontsize=9
            )
        ex.set_xlabel("t [s]")
    grid[0, 0].legend(fontsize=8)
    if bounds is not None:
        grid[1, 0].legend(fontsize=7)
    return _save(fig, path)


def noise_figure(t, noise, names: tuple[str, ...], title: str, path: Path) -> Path:
    """Fig. 7: the measurement noise added to each measured signal."""
    fig, axs = _grid(len(names), title)
    for i, (ax, name) in enumerate(zip(axs, names)):
        ax.plot(t, noise[:, i], lw=0.4)
        ax.set_title(f"noise on {name}", fontsize=9)
    for ax in axs[-4:]:
        ax.set_xlabel("t [s]")
    return _save(fig, path)


def paper_figures(
    tr: Trajectory,
    out: Path,
    label: str,
    vehicle: Vehicle | None = None,
    *,
    estimate_bounds: Mapping[str, tuple[float, float]] | None = None,
    limits: tuple[tuple[float, ...], tuple[float, ...]] | None = None,
    bounds: tuple[float, ...] | None = None,
    window: tuple[float, float] | None = None,
) -> list[Path]:
    """The figures of `asmcgen simulate`; the commands zoomed as `asmcgen paper` zooms them.
    Optional lines: the estimates' nominal values (`vehicle`) and projection (`estimate_bounds`),
    the command limits, the scenario's tracking bounds over its window."""
    return [
        estimates_figure(
            tr,
            "beta",
            f"{label}: estimates of beta1..beta8 (cf. Fig. 3)",
            out / "fig3_beta_estimates.png",
            vehicle,
            estimate_bounds,
        ),
        estimates_figure(
            tr,
            "delta",
            f"{label}: estimates of delta1..delta4 (cf. Fig. 4)",
            out / "fig4_delta_estimates.png",
            vehicle,
            estimate_bounds,
        ),
        commands_figure(
            {label: tr},
            f"{label}: control inputs (cf. Fig. 5)",
            out / "fig5_commands.png",
            scale_after=COMMANDS_SCALE_AFTER,
            limits=limits,
        ),
        tracking_figure(
            {label: tr},
            f"{label}: tracking (cf. Fig. 6)",
            out / "fig6_tracking.png",
            bounds,
            window,
        ),
    ]


# The files montecarlo_figures writes.
MONTECARLO_FIGURES = ("mc_success.png", "mc_iae.png", "mc_worst.png")


def montecarlo_figures(iae, success, diverged, worst: dict[str, tuple], out: Path) -> list[Path]:
    """Success rate, IAE histograms per channel, and the worst runs' tracking.
    worst: label -> (t, y (samples x 4), reference (4,))."""
    paths = []
    fig, ax = plt.subplots(figsize=(5, 3))
    n = len(success)
    counts = [int(success.sum()), int((~success & ~diverged).sum()), int(diverged.sum())]
    ax.bar(
        ["success", "outside bounds", "diverged"],
        counts,
        color=["tab:green", "tab:orange", "tab:red"],
    )
    ax.set_title(f"{n} runs: {100 * success.mean():.1f} % success", fontsize=10)
    paths.append(_save(fig, out / MONTECARLO_FIGURES[0]))
    fig, axs = _grid(4, "IAE per channel over the runs", sharex=False)  # m s against rad s
    for i, (ax, (name, unit)) in enumerate(zip(axs, AXES)):
        ax.hist(iae[~diverged, i], bins=40)
        ax.set_title(f"IAE of {name} [{unit} s]", fontsize=9)
    paths.append(_save(fig, out / MONTECARLO_FIGURES[1]))
    fig, axs = _grid(4, "Worst runs by total IAE")
    for label, (t, y, _ref) in worst.items():
        for i, ax in enumerate(axs):
            ax.plot(t, y[:, i], lw=0.8, label=label)
    for i, (ax, (name, unit)) in enumerate(zip(axs, AXES)):
        if worst:
            ax.axhline(next(iter(worst.values()))[2][i], color="k", ls="--", lw=1)
        ax.set_title(f"{name} [{unit}]", fontsize=9)
        ax.set_xlabel("t [s]")
    if worst:
        axs[0].legend(fontsize=7)
    paths.append(_save(fig, out / MONTECARLO_FIGURES[2]))
    return paths


def tradeoff_figure(
    fronts: dict[str, dict[str, np.ndarray]],
    marks: dict[str, tuple[np.ndarray, np.ndarray]],
    title: str,
    path: Path,
) -> Path:
    """Each law's trade-off front per channel: tracking (max |e|) against effort (total
    variation of the command), both on log axes. `fronts`: label -> {"tv": (n, 4), "max_e":
    (n, 4)} in the order of the knob; `marks`: label -> (tv (4,), max_e (4,)) of the operating
    points to mark."""
    fig, axs = plt.subplots(2, 2, figsize=(10, 7.5), squeeze=False)
    fig.suptitle(title)
    axs = axs.ravel()
    markers = "o*sDv^PXh<>"
    for i, (ax, (axis, unit)) in enumerate(zip(axs, AXES)):
        for label, f in fronts.items():
            ok = np.isfinite(f["tv"][:, i]) & np.isfinite(f["max_e"][:, i]) & (f["max_e"][:, i] > 0)
            ax.plot(f["tv"][ok, i], f["max_e"][ok, i], ".-", label=label, alpha=0.8)
        for j, (label, (tv, e)) in enumerate(marks.items()):
            ax.plot(
                tv[i],
                e[i],
                markers[j % len(markers)],
                color="k",
                mfc="k" if j == 0 else "none",
                ms=9,
                label=label,
            )  # the first filled
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"{axis}: U{i + 1}", fontsize=9)
        ax.set_xlabel(f"effort under noise: total variation of U{i + 1} [N]", fontsize=8)
        ax.set_ylabel(f"max |e_{axis}| under sin(t) [{unit}]", fontsize=8)
    handles, labels = axs[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7)
    for ax in fig.axes:
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

"""Figures of closed-loop runs, laid out like the paper's Figs. 3-8."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")  # files only: no display on the machines this runs on
import matplotlib.pyplot as plt  # noqa: E402

from .sim import Trajectory  # noqa: E402

AXES = (("z", "m"), ("phi", "rad"), ("theta", "rad"), ("psi", "rad"))


def _grid(n: int, title: str):
    cols = 2 if n <= 4 else 4
    rows = (n + cols - 1) // cols
    fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 2.6 * rows), sharex=True,
                            squeeze=False)
    fig.suptitle(title)
    return fig, axs.ravel()


def _save(fig, path: Path) -> Path:
    for ax in fig.axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def estimates_figure(tr: Trajectory, prefix: str, title: str, path: Path) -> Path:
    """Figs. 3 and 4: the estimates whose names start with `prefix`."""
    idx = [i for i, n in enumerate(tr.estimate_names) if n.startswith(prefix)]
    fig, axs = _grid(len(idx), title)
    for ax, i in zip(axs, idx):
        ax.plot(tr.t, tr.estimates[:, i])
        ax.set_title(tr.estimate_names[i].replace("_hat", " estimate"), fontsize=9)
    for ax in axs[-min(len(idx), 4):]:
        ax.set_xlabel("t [s]")
    return _save(fig, path)


def commands_figure(runs: dict[str, Trajectory], title: str, path: Path,
                    window: tuple[float, float] | None = None, scale_after: float = 0.0) -> Path:
    """Fig. 5: the control inputs U1..U4 of one or more runs, optionally over a time window.
    With `scale_after`, the axes fit the signals from that time on, so that the initial peak of
    a step (noted in the title) does not flatten the rest."""
    fig, axs = _grid(4, title)
    for label, tr in runs.items():
        m = slice(None) if window is None else (tr.t >= window[0]) & (tr.t <= window[1])
        for i, ax in enumerate(axs):
            ax.plot(tr.t[m], tr.u[m, i], lw=0.8, label=label)
    for i, ax in enumerate(axs):
        name = f"U{i + 1} [N]"
        if scale_after:
            late = np.concatenate([tr.u[tr.t >= scale_after, i] for tr in runs.values()])
            peak = max(float(np.abs(tr.u[:, i]).max()) for tr in runs.values())
            lo, hi = float(late.min()), float(late.max())
            pad = 0.1 * (hi - lo) + 1e-9
            ax.set_ylim(lo - pad, hi + pad)
            name += f", axis from t = {scale_after:g} s (peak |U| {peak:.4g})"
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("t [s]")
    if len(runs) > 1:
        axs[0].legend(fontsize=8)
    return _save(fig, path)


def tracking_figure(runs: dict[str, Trajectory], title: str, path: Path) -> Path:
    """Figs. 6 and 8: altitude and attitude of one or more runs against the reference."""
    fig, axs = _grid(4, title)
    first = next(iter(runs.values()))
    for i, (ax, (name, unit)) in enumerate(zip(axs, AXES)):
        ax.plot(first.t, first.ref[:, i], "k--", lw=1, label="reference")
        for label, tr in runs.items():
            ax.plot(tr.t, tr.y[:, i], lw=1, label=label)
        ax.set_title(f"{name} [{unit}]", fontsize=9)
        ax.set_xlabel("t [s]")
    axs[0].legend(fontsize=8)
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


def paper_figures(tr: Trajectory, out: Path, label: str) -> list[Path]:
    return [
        estimates_figure(tr, "beta", f"{label}: estimates of beta1..beta8 (cf. Fig. 3)",
                         out / "fig3_beta_estimates.png"),
        estimates_figure(tr, "delta", f"{label}: estimates of delta1..delta4 (cf. Fig. 4)",
                         out / "fig4_delta_estimates.png"),
        commands_figure({label: tr}, f"{label}: control inputs (cf. Fig. 5)",
                        out / "fig5_commands.png"),
        tracking_figure({label: tr}, f"{label}: tracking (cf. Fig. 6)", out / "fig6_tracking.png"),
    ]


def montecarlo_figures(iae, success, diverged, worst: dict[str, tuple], out: Path) -> list[Path]:
    """Success rate, IAE histograms per channel, and the worst runs' tracking.
    worst: label -> (t, y (samples x 4), reference (4,))."""
    paths = []
    fig, ax = plt.subplots(figsize=(5, 3))
    n = len(success)
    counts = [int(success.sum()), int((~success & ~diverged).sum()), int(diverged.sum())]
    ax.bar(["success", "outside bounds", "diverged"], counts, color=["tab:green", "tab:orange",
                                                                       "tab:red"])
    ax.set_title(f"{n} runs: {100 * success.mean():.1f} % success", fontsize=10)
    paths.append(_save(fig, out / "mc_success.png"))
    fig, axs = _grid(4, "IAE per channel over the runs")
    for i, (ax, (name, unit)) in enumerate(zip(axs, AXES)):
        ax.hist(iae[~diverged, i], bins=40)
        ax.set_title(f"IAE of {name} [{unit} s]", fontsize=9)
    paths.append(_save(fig, out / "mc_iae.png"))
    fig, axs = _grid(4, "Worst runs by total IAE")
    for label, (t, y, _ref) in worst.items():
        for i, ax in enumerate(axs):
            ax.plot(t, y[:, i], lw=0.8, label=label)
    for i, (ax, (name, unit)) in enumerate(zip(axs, AXES)):
        if worst:
            ax.axhline(next(iter(worst.values()))[2][i], color="k", ls="--", lw=1)
        ax.set_title(f"{name} [{unit}]", fontsize=9)
        ax.set_xlabel("t [s]")
    axs[0].legend(fontsize=7)
    paths.append(_save(fig, out / "mc_worst.png"))
    return paths

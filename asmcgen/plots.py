"""Figures of a closed-loop run, laid out like the paper's Figs. 3-6."""

from __future__ import annotations

from pathlib import Path

import matplotlib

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


def commands_figure(tr: Trajectory, title: str, path: Path) -> Path:
    """Fig. 5: the control inputs U1..U4."""
    fig, axs = _grid(4, title)
    for i, ax in enumerate(axs):
        ax.plot(tr.t, tr.u[:, i])
        ax.set_title(f"U{i + 1} [N]", fontsize=9)
        ax.set_xlabel("t [s]")
    return _save(fig, path)


def tracking_figure(tr: Trajectory, title: str, path: Path) -> Path:
    """Fig. 6: altitude and attitude against their references."""
    fig, axs = _grid(4, title)
    for i, (ax, (name, unit)) in enumerate(zip(axs, AXES)):
        ax.plot(tr.t, tr.ref[:, i], "k--", lw=1, label="reference")
        ax.plot(tr.t, tr.y[:, i], label="measured")
        ax.set_title(f"{name} [{unit}]", fontsize=9)
        ax.set_xlabel("t [s]")
    axs[0].legend(fontsize=8)
    return _save(fig, path)


def paper_figures(tr: Trajectory, out: Path, label: str) -> list[Path]:
    return [
        estimates_figure(tr, "beta", f"{label}: estimates of beta1..beta8 (cf. Fig. 3)",
                         out / "fig3_beta_estimates.png"),
        estimates_figure(tr, "delta", f"{label}: estimates of delta1..delta4 (cf. Fig. 4)",
                         out / "fig4_delta_estimates.png"),
        commands_figure(tr, f"{label}: control inputs (cf. Fig. 5)", out / "fig5_commands.png"),
        tracking_figure(tr, f"{label}: tracking (cf. Fig. 6)", out / "fig6_tracking.png"),
    ]

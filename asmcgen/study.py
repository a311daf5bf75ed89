"""Section 4.1 of the paper reproduced with the generated C of all three laws.

Seven closed-loop runs of the paper scenario (steps to 8 m and 0.5 rad, sin(t) disturbances):
ASMC, LQR and ADRC without and with measurement noise (Figs. 3-8), and ASMC with sgn instead of
the saturation (Remark 1). Each run's metrics come from its CSV columns, so the report can be
recomputed from the files it sits next to; the report then weighs each of the paper's claims
against those numbers.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from . import laws, pipeline
from .config import Config
from .laws import hover
from .laws.adrc import BANDWIDTH_RATIO
from .laws.base import MEASUREMENT_FIELDS
from .metrics import CommandMetrics, StepMetrics, command_metrics, step_metrics
from .sim import Scenario, Trajectory, make_plant, simulate

LABELS = {"asmc": "ASMC", "lqr": "LQR", "adrc": "ADRC", "asmc_sign": "ASMC, sgn"}

# Remark 2: the paper shows its noise (Fig. 7) but gives no level. Zero-mean white Gaussian noise,
# independent per signal and sample, of the order of an AR.Drone 2.0's sonar altitude, its
# attitude estimate and its gyros; the same seeded sequence for every controller.
NOISE_SIGMA = {"z": 0.01, "phi": 0.005, "theta": 0.005, "psi": 0.005,      # m, rad
               "dz": 0.05, "dphi": 0.02, "dtheta": 0.02, "dpsi": 0.02}    # m/s, rad/s

# (experiment, controller): the runs, in the order they are flown and reported.
RUNS = (("nominal", "asmc"), ("nominal", "lqr"), ("nominal", "adrc"),
        ("noise", "asmc"), ("noise", "lqr"), ("noise", "adrc"),
        ("sign", "asmc_sign"))
EXPERIMENTS = {"nominal": "sin(t) disturbances (Figs. 3-6)",
               "noise": "sin(t) disturbances and measurement noise (Figs. 7-8)",
               "sign": "sin(t) disturbances, ASMC with sgn(s) instead of sat(s/Phi) (Remark 1)"}

METRIC_COLUMNS = (("rise_time", "rise [s]"), ("settling_time", "settle 2 % [s]"),
                  ("overshoot", "overshoot [%]"), ("steady_state_error", "e_ss"),
                  ("iae", "IAE"), ("ise", "ISE"), ("itae", "ITAE"),
                  ("max_abs", "max abs U"), ("total_variation", "TV(U)"),
                  ("chattering", "TV(U) in window"))


def controllers(base: Config) -> dict[str, Config]:
    """The configurations of the study: the base file's vehicle and step under each law (its
    section of the file, or the law's defaults), and ASMC with sgn."""
    asmc = laws.with_law(base, "asmc", "asmc")
    sections = dict(asmc.law_sections)
    sections["asmc"] = {**sections["asmc"], "switching": "sign"}
    return {"asmc": asmc, "lqr": laws.with_law(base, "lqr", "lqr"),
            "adrc": laws.with_law(base, "adrc", "adrc"),
            "asmc_sign": replace(asmc, name="asmc_sign", law_sections=sections)}


def measurement_noise(steps: int, seed: int) -> np.ndarray:
    """(steps + 1, 8) noise samples in the order of the measurement fields."""
    sigma = np.array([NOISE_SIGMA[f] for f in MEASUREMENT_FIELDS])
    return np.random.default_rng(seed).standard_normal((steps + 1, sigma.size)) * sigma


@dataclass
class Run:
    experiment: str
    controller: str
    trajectory: Trajectory

    @property
    def key(self) -> str:
        return f"{self.experiment}-{self.controller}"

    @property
    def label(self) -> str:
        return LABELS[self.controller]


def fly(base: Config, scenario: Scenario, plant_kind: str, seed: int, workdir: Path,
        progress: Callable[[str], None] = lambda line: None) -> tuple[list[Run], np.ndarray]:
    """Every run of the study with the generated C; returns the runs and the noise used."""
    configs = controllers(base)
    compiled = {name: pipeline.c_controller(cfg, Path(workdir) / name)
                for name, cfg in configs.items()}
    steps = int(round(scenario.duration / base.sample_time))
    noise = measurement_noise(steps, seed)
    runs = []
    for i, (experiment, name) in enumerate(RUNS):
        cfg = configs[name]
        program, controller = compiled[name]
        start = time.perf_counter()
        tr = simulate(controller, make_plant(cfg, scenario, plant_kind), scenario,
                      cfg.sample_time, program.state_names(),
                      noise=noise if experiment == "noise" else None)
        runs.append(Run(experiment, name, tr))
        progress(f"[{i + 1}/{len(RUNS)}] {experiment:<8} {LABELS[name]:<10} "
                 f"{time.perf_counter() - start:5.1f} s")
    return runs, noise


# --- metrics, from the columns of a run's CSV ----------------------------------------------------

def metrics_of(columns: dict[str, np.ndarray], window: tuple[float, float]
               ) -> dict[str, tuple[StepMetrics, CommandMetrics]]:
    """Per channel, the step figures of the true output and the figures of its command."""
    t = columns["t"]
    return {axis: (step_metrics(t, columns[f"x.{axis}"], float(columns[f"ref.{axis}"][-1]),
                                window),
                   command_metrics(t, columns[f"u.U{i + 1}"], window))
            for i, axis in enumerate(hover.AXES)}


def read_csv(path: Path) -> dict[str, np.ndarray]:
    data = np.genfromtxt(path, delimiter=",", names=True, deletechars="")
    return {name: np.asarray(data[name], dtype=float) for name in data.dtype.names}


def fmt(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.4g}"


def table_rows(key: str, label: str, m: dict[str, tuple[StepMetrics, CommandMetrics]]
               ) -> list[list[str]]:
    rows = []
    for axis, (sm, cm) in m.items():
        values = {**sm.as_dict(), **cm.as_dict()}
        rows.append([key, label, axis] + [fmt(values[k]) for k, _ in METRIC_COLUMNS])
    return rows


# --- the paper's claims --------------------------------------------------------------------------

@dataclass(frozen=True)
class Claim:
    text: str          # the claim, as the paper makes it
    verdict: str       # "supported", "partly supported" or "not supported"
    evidence: str      # the numbers


def _verdict(flags: list[bool]) -> str:
    return "supported" if all(flags) else "partly supported" if any(flags) else "not supported"


def claims(m: dict[str, dict[str, tuple[StepMetrics, CommandMetrics]]],
           window: tuple[float, float]) -> list[Claim]:
    """`m`: run key -> its metrics. Each claim is decided on the numbers it quotes."""
    during = f"for t in [{window[0]:g}, {window[1]:g}] s"
    def ess(key, axis):
        return m[key][axis][0].steady_state_error

    def step(key, axis, what):
        return getattr(m[key][axis][0], what)

    out = []
    # Fig. 6 text: "the oscillation produced by LQR and ADRC is indeed larger than ASMC".
    flags, parts = [], []
    for axis in hover.AXES:
        a, l, d = (ess(f"nominal-{c}", axis) for c in ("asmc", "lqr", "adrc"))
        flags.append(a < min(l, d))
        parts.append(f"{axis}: ASMC {fmt(a)}, LQR {fmt(l)}, ADRC {fmt(d)}")
    out.append(Claim("Under the sin(t) disturbances ASMC tracks with less oscillation than LQR and "
                     "ADRC (Fig. 6).", _verdict(flags),
                     f"max |e| {during}: " + "; ".join(parts) + "."))
    # "Although the tracking speed of LQR is faster, it produces a larger oscillation in altitude."
    la, ll = step("nominal-asmc", "z", "rise_time"), step("nominal-lqr", "z", "rise_time")
    ea, el = ess("nominal-asmc", "z"), ess("nominal-lqr", "z")
    out.append(Claim("LQR tracks faster than ASMC but oscillates more in altitude (Fig. 6).",
                     _verdict([ll < la, el > ea]),
                     f"altitude rise time: LQR {fmt(ll)} s, ASMC {fmt(la)} s; max |e_z| "
                     f"{during}: LQR {fmt(el)} m, ASMC {fmt(ea)} m."))
    # "the tracking speed of ASMC is faster than that of ADRC."
    flags, parts = [], []
    for axis in hover.AXES:
        a, d = step("nominal-asmc", axis, "rise_time"), step("nominal-adrc", axis, "rise_time")
        flags.append(a < d)
        parts.append(f"{axis}: ASMC {fmt(a)} s, ADRC {fmt(d)} s")
    out.append(Claim("ASMC tracks faster than ADRC (Fig. 6).", _verdict(flags),
                     "rise time (10-90 %): " + "; ".join(parts) + "."))
    # Fig. 8: "the measurement noise has a greater impact on control capability of LQR, and even
    # the reference signal cannot be tracked in the roll and pitch channels".
    flags, parts = [], []
    for axis in hover.AXES:
        growth = {c: ess(f"noise-{c}", axis) - ess(f"nominal-{c}", axis)
                  for c in ("asmc", "lqr", "adrc")}
        flags.append(growth["lqr"] > max(growth["asmc"], growth["adrc"]))
        parts.append(f"{axis}: " + ", ".join(f"{LABELS[c]} {fmt(g)}" for c, g in growth.items()))
    out.append(Claim("Measurement noise degrades LQR the most (Fig. 8).", _verdict(flags),
                     f"growth of max |e| {during} from the nominal to the noisy run: "
                     + "; ".join(parts) + "."))
    # Fig. 8: "the control performance of ASMC is better than that of LQR and ADRC in terms of
    # tracking accuracy in attitude channel when the measurement noise is involved".
    flags, parts = [], []
    for axis in hover.AXES[1:]:
        a, l, d = (ess(f"noise-{c}", axis) for c in ("asmc", "lqr", "adrc"))
        flags.append(a < min(l, d))
        parts.append(f"{axis}: ASMC {fmt(a)}, LQR {fmt(l)}, ADRC {fmt(d)}")
    out.append(Claim("Under measurement noise ASMC tracks the attitude more accurately than LQR "
                     "and ADRC (Fig. 8).", _verdict(flags),
                     f"max |e| {during}: " + "; ".join(parts) + " rad."))
    # Remark 1: saturation in place of sgn suppresses the chattering.
    flags, parts = [], []
    for axis in hover.AXES:
        sat, sgn = (m[k][axis][1].chattering for k in ("nominal-asmc", "sign-asmc_sign"))
        flags.append(sat < sgn)
        parts.append(f"{axis}: sgn {fmt(sgn)}, sat {fmt(sat)} ({fmt(sgn / sat)}x)")
    out.append(Claim("The saturation of Remark 1 suppresses the chattering of sgn(s).",
                     _verdict(flags),
                     f"total variation of U {during}: " + "; ".join(parts) + "."))
    return out


# --- the report ----------------------------------------------------------------------------------

def _markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    return (["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            + ["| " + " | ".join(r) + " |" for r in rows])


def bandwidth_lines(configs: dict[str, Config]) -> list[str]:
    """How the baselines are matched to ASMC, with each channel's numbers."""
    c = configs["asmc"].params["c"]
    lqr, adrc = configs["lqr"], configs["adrc"]
    gains = laws.lqr.design(lqr)
    rows = []
    for i, axis in enumerate(hover.AXES):
        s = np.log(np.array(gains[i].poles)) / lqr.sample_time   # continuous equivalents
        wn = float(np.abs(s).max())
        zeta = float(-s.real.max() / np.abs(s[np.argmax(s.real)]))
        wc, wo = adrc.params["omega_c"][i], adrc.params["omega_o"][i]
        rows.append([axis, fmt(c[i]), fmt(wn), fmt(zeta), fmt(wc), fmt(wc * BANDWIDTH_RATIO),
                     fmt(wo)])
    return [
        "Rule: each baseline's nominal closed loop (hover linearization, true parameters) has the "
        "-3 dB bandwidth of ASMC's sliding motion e' = -c e, which is c rad/s. LQR: weights "
        "q_error = c^4, q_rate = 0, r = 1 on the commanded acceleration, a Butterworth pair at "
        "c rad/s (its -3 dB bandwidth). ADRC: omega_c = c / sqrt(sqrt(2) - 1), whose critically "
        "damped pair has its -3 dB bandwidth at c; observer omega_o = 10 omega_c. The rule matches "
        "the speed of tracking, not the rejection of disturbances: ASMC's reaching gains add a "
        "much faster loop (k/beta, e.g. k1/m = 429 1/s) that the baselines do not have.",
        "",
        *_markdown_table(["channel", "ASMC c [rad/s]", "LQR |s| [rad/s]", "LQR damping",
                          "ADRC omega_c [rad/s]", "ADRC -3 dB [rad/s]", "ADRC omega_o [rad/s]"],
                         rows),
    ]


def report(configs: dict[str, Config], scenario: Scenario, plant_kind: str, seed: int,
           metrics: dict[str, dict[str, tuple[StepMetrics, CommandMetrics]]]) -> str:
    base = configs["asmc"]
    w = scenario.window
    lines = [
        "# Section 4.1 of Huang et al. (2021), reproduced with the generated C",
        "",
        f"Scenario `{scenario.name}`: from rest, steps to z = 8 m and phi = theta = psi = 0.5 rad, "
        f"disturbances sin(t) on every channel, {scenario.duration:g} s at Ts = "
        f"{base.sample_time:g} s, on the {plant_kind} plant. Configuration "
        f"`{base.source}` (SHA-256 `{base.sha256()[:16]}`). Every controller is its generated C, "
        "compiled with gcc and called through cffi at every step.",
        "",
        "Measurement noise (runs `noise-*`, Fig. 7): zero-mean white Gaussian, independent per "
        "signal and sample, seed " + str(seed) + ", the same sequence for every controller; "
        "sigma: " + ", ".join(f"{k} {v:g}" for k, v in NOISE_SIGMA.items())
        + " (m, rad, m/s, rad/s).",
        "",
        "## Tuning of the baselines",
        "",
        *bandwidth_lines(configs),
        "",
        "## Verdict on the paper's claims",
        "",
    ]
    for c in claims(metrics, w):
        lines += [f"- **{c.verdict.capitalize()}:** {c.text} {c.evidence}"]
    activity = ", ".join(f"{LABELS[c]} {fmt(metrics[f'noise-{c}']['z'][1].chattering)} N"
                         for c in ("asmc", "lqr", "adrc"))
    lines += [
        "",
        "Not claimed by the paper, but measured: under noise the total variation of U1 for t in "
        f"[{w[0]:g}, {w[1]:g}] s is {activity}. ASMC's reaching gain (k1 = "
        f"{fmt(base.params['k'][0])}) acts on the noisy vertical speed, so its tracking holds at "
        "the price of the busiest thrust command of the three.",
    ]
    lines += [
        "",
        "## Metrics",
        "",
        "Per run and channel, of the true output (not the noisy measurement): rise time 10-90 %, "
        "2 % settling time (n/a: outside the band at the end), overshoot in % of the step, "
        f"e_ss = max |e| for t in [{w[0]:g}, {w[1]:g}] s (m or rad), IAE, ISE and ITAE over the "
        "whole run, max |U| (N), and the total variation of U (N) over the run and, as the "
        "chattering measure, over the same window, where the steps' transient does not mask it. "
        "Each run's CSV (`<run>.csv`) recomputes its rows.",
        "",
    ]
    rows = []
    for key, m in metrics.items():
        controller = key.split("-", 1)[1]
        rows += table_rows(key, LABELS[controller], m)
    lines += _markdown_table(["run", "controller", "channel"] + [h for _, h in METRIC_COLUMNS],
                             rows)
    lines += ["", "## Runs", ""]
    lines += [f"- `{key}`: {LABELS[key.split('-', 1)[1]]}, {EXPERIMENTS[key.split('-')[0]]}"
              for key in metrics]
    lines += ["", "## Figures", ""] + [f"- `{name}`: {what}" for name, what in FIGURES]
    return "\n".join(lines) + "\n"


FIGURES = (
    ("fig3_beta_estimates.png", "ASMC's estimates of beta1..beta8 (Fig. 3)"),
    ("fig4_delta_estimates.png", "ASMC's estimates of delta1..delta4 (Fig. 4)"),
    ("fig5_commands.png", "control inputs of the three controllers (Fig. 5)"),
    ("fig6_tracking.png", "tracking of the three controllers (Fig. 6)"),
    ("fig7_noise.png", "the measurement noise (Fig. 7)"),
    ("fig8_tracking_noise.png", "tracking under measurement noise (Fig. 8)"),
    ("remark1_chattering.png", "ASMC's inputs with sat and with sgn (Remark 1)"),
)


def write_outputs(runs: list[Run], noise: np.ndarray, configs: dict[str, Config],
                  scenario: Scenario, plant_kind: str, seed: int, out: Path
                  ) -> dict[str, dict[str, tuple[StepMetrics, CommandMetrics]]]:
    """CSV per run, figures and report.md into the (existing, empty) folder `out`."""
    from . import plots  # matplotlib is slow to import; only the figures need it

    metrics = {}
    for run in runs:
        path = out / f"{run.key}.csv"
        run.trajectory.write_csv(path)
        metrics[run.key] = metrics_of(read_csv(path), scenario.window)
    by = {r.key: r for r in runs}
    nominal = {r.label: r.trajectory for r in runs if r.experiment == "nominal"}
    noisy = {r.label: r.trajectory for r in runs if r.experiment == "noise"}
    asmc = by["nominal-asmc"].trajectory
    plots.estimates_figure(asmc, "beta", "ASMC: estimates of beta1..beta8 (cf. Fig. 3)",
                           out / FIGURES[0][0])
    plots.estimates_figure(asmc, "delta", "ASMC: estimates of delta1..delta4 (cf. Fig. 4)",
                           out / FIGURES[1][0])
    plots.commands_figure(nominal, "Control inputs (cf. Fig. 5)", out / FIGURES[2][0],
                          scale_after=0.5)
    plots.tracking_figure(nominal, "Tracking under sin(t) disturbances (cf. Fig. 6)",
                          out / FIGURES[3][0])
    plots.noise_figure(asmc.t, noise, MEASUREMENT_FIELDS, "Measurement noise (cf. Fig. 7)",
                       out / FIGURES[4][0])
    plots.tracking_figure(noisy, "Tracking under measurement noise (cf. Fig. 8)",
                          out / FIGURES[5][0])
    plots.commands_figure({"sat(s/Phi)": asmc, "sgn(s)": by["sign-asmc_sign"].trajectory},
                          "ASMC inputs with sat and with sgn (Remark 1)", out / FIGURES[6][0],
                          scale_after=0.5)
    (out / "report.md").write_text(report(configs, scenario, plant_kind, seed, metrics),
                                   encoding="utf-8")
    return metrics

"""Section 4.1 of the paper reproduced with the generated C of all three laws, the baselines
compared with ASMC at matched effort, at matched tracking, and under the old bandwidth rule.

First each law's trade-off front (`fronts`): tracking under the paper's disturbance against
effort under the study's measurement noise, one knob of aggressiveness swept. On each baseline's
front the study picks the point with ASMC's effort (the shipped `lqr.toml`, `adrc.toml`,
`lqr_integral.toml`), and the point with ASMC's tracking. Then the runs of the paper scenario
(steps to 8 m and 0.5 rad, sin(t) disturbances), each in the batch loop in C: every controller
without and with measurement noise (Figs. 3-8), ASMC with sgn instead of the saturation
(Remark 1), and a constant offset disturbance, which integral action removes. Each run's metrics
come from its CSV columns, so the report can be recomputed from the files it sits next to; the
report then weighs each of the paper's claims against those numbers, once per tuning.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import fronts, laws, pipeline
from .config import Config
from .errors import UserError
from .fronts import NOISE_SIGMA, Flyer, Match, Point, measurement_noise
from .laws import hover
from .laws.adrc import BANDWIDTH_RATIO
from .laws.base import MEASUREMENT_FIELDS
from .metrics import CommandMetrics, StepMetrics, command_metrics, step_metrics
from .sim import Scenario, Trajectory

__all__ = ["NOISE_SIGMA", "measurement_noise"]

LABELS = {
    "asmc": "ASMC",
    "asmc_sign": "ASMC, sgn",
    "lqr": "LQR",
    "adrc": "ADRC",
    "lqr_int": "LQR + integral",
    "lqr_trk": "LQR, matched tracking",
    "adrc_trk": "ADRC, matched tracking",
    "lqr_bw": "LQR, bandwidth rule",
    "adrc_bw": "ADRC, bandwidth rule",
}

# The tunings of the baselines, each judged on its own: tuning -> (phrase, LQR run, ADRC run).
TUNINGS = {
    "effort": ("at matched effort", "lqr", "adrc"),
    "tracking": ("at matched tracking", "lqr_trk", "adrc_trk"),
    "bandwidth": ("with the bandwidth rule", "lqr_bw", "adrc_bw"),
}
BASELINES = ("lqr", "adrc", "lqr_int", "lqr_trk", "adrc_trk", "lqr_bw", "adrc_bw")
# (knob, quantity matched) of each matched baseline
MATCHED = {
    "lqr": ("lqr", "tv"),
    "adrc": ("adrc", "tv"),
    "lqr_int": ("lqr_int", "tv"),
    "lqr_trk": ("lqr", "max_e"),
    "adrc_trk": ("adrc", "max_e"),
}

# (experiment, controller): the runs, in the order they are flown and reported.
RUNS = (
    tuple(("nominal", c) for c in ("asmc",) + BASELINES)
    + tuple(("noise", c) for c in ("asmc",) + BASELINES)
    + (("sign", "asmc_sign"),)
    + tuple(("offset", c) for c in ("asmc", "lqr", "lqr_int", "adrc"))
)
EXPERIMENTS = {
    "nominal": "sin(t) disturbances (Figs. 3-6)",
    "noise": "sin(t) disturbances and measurement noise (Figs. 7-8)",
    "sign": "sin(t) disturbances, ASMC with sgn(s) instead of sat(s/Phi) (Remark 1)",
    "offset": "a constant disturbance of 1 (m/s^2, rad/s^2) on every channel",
}

METRIC_COLUMNS = (
    ("rise_time", "rise [s]"),
    ("settling_time", "settle 2 % [s]"),
    ("overshoot", "overshoot [%]"),
    ("steady_state_error", "e_ss"),
    ("iae", "IAE"),
    ("ise", "ISE"),
    ("itae", "ITAE"),
    ("max_abs", "max abs U"),
    ("total_variation", "TV(U)"),
    ("chattering", "TV(U) in window"),
)


# The old rule: each baseline's nominal loop with the -3 dB bandwidth c of ASMC's sliding motion,
# scale 1 of the LQR and ADRC knobs.
BANDWIDTH = {"lqr_bw": "lqr", "adrc_bw": "adrc"}


def controllers(base: Config, matches: dict[str, Match]) -> dict[str, Config]:
    """The configurations of the runs: ASMC of the base file, with sat and with sgn, and every
    baseline at its matched point or by the bandwidth rule."""
    asmc = laws.with_law(base, "asmc", "asmc")
    sections = {**asmc.law_sections, "asmc": replace(asmc.params, switching="sign")}
    out = {"asmc": asmc, "asmc_sign": replace(asmc, name="asmc_sign", law_sections=sections)}
    for name, m in matches.items():
        # The knob's C name, not the run's: the runner compiled for the matched point is reused.
        out[name] = fronts.KNOBS[m.knob].config(base, m.point.scale)
    return out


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


@dataclass
class Study:
    """Everything `asmcgen paper` measured."""

    base: Config
    asmc_point: Point
    fronts: dict[str, list[Point]]
    matches: dict[str, Match]
    configs: dict[str, Config]
    runs: list[Run]
    noise: np.ndarray
    seconds: dict[str, float]


def _match_job(args) -> Match:
    base, work, plant, seed, name, target, front = args
    knob, quantity = MATCHED[name]
    return fronts.match(base, knob, quantity, target, front, Flyer(Path(work), plant, seed))


def fly(
    base: Config,
    scenario: Scenario,
    plant_kind: str,
    seed: int,
    workdir: Path,
    progress: Callable[[str], None] = lambda line: None,
    quick: bool = False,
) -> Study:
    """The fronts, the matched points, then every run of the study, all in the batch loop."""
    from concurrent.futures import ProcessPoolExecutor

    t0 = time.perf_counter()
    work = Path(workdir)
    flyer = Flyer(work, plant_kind, seed)
    asmc = laws.with_law(base, "asmc", "asmc")
    pipeline.generate(asmc)  # a design that fails its checks is refused here, as by generate
    asmc_point = fronts.evaluate(flyer, "asmc", 1.0, asmc)
    if not asmc_point.stable:
        raise UserError(
            f"{base.source}: ASMC with these gains does not fly the paper scenario "
            "(or fails its design checks at this sample_time): there is no effort "
            "to match the baselines to"
        )
    sweep = fronts.sweep(base, work, plant_kind, seed, quick, progress)
    t1 = time.perf_counter()
    progress(f"fronts flown in {t1 - t0:.1f} s; matching {', '.join(MATCHED)}")
    jobs = []
    for name, (knob, quantity) in MATCHED.items():
        jobs.append(
            (base, str(work), plant_kind, seed, name, getattr(asmc_point, quantity), sweep[knob])
        )
    with ProcessPoolExecutor(max_workers=2) as pool:
        matches = dict(zip(MATCHED, pool.map(_match_job, jobs)))
    for name, knob in BANDWIDTH.items():
        point = fronts.evaluate(flyer, knob, 1.0, fronts.KNOBS[knob].config(base, 1.0))
        matches[name] = Match(knob, "bandwidth", (math.nan,) * 4, point, (True,) * 4)
    t2 = time.perf_counter()
    progress(f"matched in {t2 - t1:.1f} s")
    configs = controllers(base, matches)
    steps = int(round(scenario.duration / base.sample_time))
    noise = measurement_noise(steps, seed)
    runs = []
    for i, (experiment, name) in enumerate(RUNS):
        start = time.perf_counter()
        disturbance = "offset" if experiment == "offset" else "sin"
        tr = flyer.fly(
            configs[name],
            disturbance,
            noisy=experiment == "noise",
            estimates=name.startswith("asmc"),
        )
        runs.append(Run(experiment, name, tr))
        progress(
            f"[{i + 1}/{len(RUNS)}] {experiment:<8} {LABELS[name]:<22} "
            f"{time.perf_counter() - start:5.2f} s"
        )
    t3 = time.perf_counter()
    return Study(
        base,
        asmc_point,
        sweep,
        matches,
        configs,
        runs,
        noise,
        {"fronts": t1 - t0, "matching": t2 - t1, "runs": t3 - t2},
    )


# --- metrics, from the columns of a run's CSV ----------------------------------------------------


def metrics_of(
    columns: dict[str, np.ndarray], window: tuple[float, float]
) -> dict[str, tuple[StepMetrics, CommandMetrics]]:
    """Per channel, the step figures of the true output and the figures of its command."""
    t = columns["t"]
    return {
        axis: (
            step_metrics(t, columns[f"x.{axis}"], float(columns[f"ref.{axis}"][-1]), window),
            command_metrics(t, columns[f"u.U{i + 1}"], window),
        )
        for i, axis in enumerate(hover.AXES)
    }


def write_csv(tr: Trajectory, path: Path) -> None:
    """The run's columns (`Trajectory.columns`), every value to 17 significant digits, which
    reads back as the same double."""
    _write_columns((tr.columns(), path))


def _write_columns(args: tuple[dict[str, np.ndarray], Path]) -> None:
    cols, path = args
    np.savetxt(
        path,
        np.column_stack(list(cols.values())),
        fmt="%.17g",
        delimiter=",",
        header=",".join(cols),
        comments="",
    )


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, encoding="utf-8") as fh:
        names = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(names)}


def fmt(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.4g}"


def table_rows(
    key: str, label: str, m: dict[str, tuple[StepMetrics, CommandMetrics]]
) -> list[list[str]]:
    rows = []
    for axis, (sm, cm) in m.items():
        values = {**sm.as_dict(), **cm.as_dict()}
        rows.append([key, label, axis] + [fmt(values[k]) for k, _ in METRIC_COLUMNS])
    return rows


# --- the paper's claims --------------------------------------------------------------------------


@dataclass(frozen=True)
class Claim:
    text: str  # the claim, as the paper makes it
    verdict: str  # "supported", "partly supported" or "not supported"
    evidence: str  # the numbers


def _verdict(flags: list[bool]) -> str:
    return "supported" if all(flags) else "partly supported" if any(flags) else "not supported"


def claims(
    m: dict[str, dict[str, tuple[StepMetrics, CommandMetrics]]],
    window: tuple[float, float],
    tuning: str = "effort",
) -> list[Claim]:
    """`m`: run key -> its metrics. Each of the paper's claims about the baselines, decided on
    the numbers it quotes, for the baselines of `tuning` (a key of TUNINGS)."""
    where, lqr, adrc = TUNINGS[tuning]
    during = f"for t in [{window[0]:g}, {window[1]:g}] s"
    trio = ("asmc", lqr, adrc)
    names = {"asmc": "ASMC", lqr: "LQR", adrc: "ADRC"}

    def ess(key, axis):
        return m[key][axis][0].steady_state_error

    def step(key, axis, what):
        return getattr(m[key][axis][0], what)

    def claim(text, flags, evidence):
        return Claim(f"{where[0].upper()}{where[1:]}: {text}", _verdict(flags), evidence)

    out = []
    # At matched tracking the oscillation under sin(t) is the matched quantity: equal by
    # construction (the matched-points table gives it), so no verdict rests on it there.
    matched_oscillation = tuning == "tracking"
    # Fig. 6 text: "the oscillation produced by LQR and ADRC is indeed larger than ASMC".
    flags, parts = [], []
    for axis in hover.AXES:
        a, l, d = (ess(f"nominal-{c}", axis) for c in trio)
        flags.append(a < min(l, d))
        parts.append(f"{axis}: ASMC {fmt(a)}, LQR {fmt(l)}, ADRC {fmt(d)}")
    if not matched_oscillation:
        out.append(
            claim(
                "under the sin(t) disturbances ASMC tracks with less oscillation than "
                "LQR and ADRC (Fig. 6).",
                flags,
                f"max |e| {during}: " + "; ".join(parts) + ".",
            )
        )
    # "Although the tracking speed of LQR is faster, it produces a larger oscillation in altitude."
    la, ll = step("nominal-asmc", "z", "rise_time"), step(f"nominal-{lqr}", "z", "rise_time")
    ea, el = ess("nominal-asmc", "z"), ess(f"nominal-{lqr}", "z")
    if matched_oscillation:
        out.append(
            claim(
                "LQR tracks faster than ASMC (Fig. 6); its oscillation in altitude is "
                "the matched quantity.",
                [ll < la],
                f"altitude rise time: LQR {fmt(ll)} s, ASMC {fmt(la)} s; max |e_z| "
                f"{during}, matched: LQR {fmt(el)} m, ASMC {fmt(ea)} m.",
            )
        )
    else:
        out.append(
            claim(
                "LQR tracks faster than ASMC but oscillates more in altitude (Fig. 6).",
                [ll < la, el > ea],
                f"altitude rise time: LQR {fmt(ll)} s, ASMC {fmt(la)} s; max |e_z| "
                f"{during}: LQR {fmt(el)} m, ASMC {fmt(ea)} m.",
            )
        )
    # "the tracking speed of ASMC is faster than that of ADRC."
    flags, parts = [], []
    for axis in hover.AXES:
        a, d = step("nominal-asmc", axis, "rise_time"), step(f"nominal-{adrc}", axis, "rise_time")
        flags.append(a < d)
        parts.append(f"{axis}: ASMC {fmt(a)} s, ADRC {fmt(d)} s")
    out.append(
        claim(
            "ASMC tracks faster than ADRC (Fig. 6).",
            flags,
            "rise time (10-90 %): " + "; ".join(parts) + ".",
        )
    )
    # Fig. 8: "the measurement noise has a greater impact on control capability of LQR, and even
    # the reference signal cannot be tracked in the roll and pitch channels".
    flags, parts = [], []
    for axis in hover.AXES:
        growth = {c: ess(f"noise-{c}", axis) - ess(f"nominal-{c}", axis) for c in trio}
        flags.append(growth[lqr] > max(growth["asmc"], growth[adrc]))
        parts.append(f"{axis}: " + ", ".join(f"{names[c]} {fmt(g)}" for c, g in growth.items()))
    out.append(
        claim(
            "measurement noise degrades LQR the most (Fig. 8).",
            flags,
            f"growth of max |e| {during} from the nominal to the noisy run: "
            + "; ".join(parts)
            + ".",
        )
    )
    # Fig. 8: "the control performance of ASMC is better than that of LQR and ADRC in terms of
    # tracking accuracy in attitude channel when the measurement noise is involved".
    flags, parts = [], []
    for axis in hover.AXES[1:]:
        a, l, d = (ess(f"noise-{c}", axis) for c in trio)
        flags.append(a < min(l, d))
        parts.append(f"{axis}: ASMC {fmt(a)}, LQR {fmt(l)}, ADRC {fmt(d)}")
    out.append(
        claim(
            "under measurement noise ASMC tracks the attitude more accurately than LQR "
            "and ADRC (Fig. 8).",
            flags,
            f"max |e| {during}: " + "; ".join(parts) + " rad.",
        )
    )
    # Not a claim of the paper but the other half of every comparison: the effort each law
    # spends under noise, the price of its tracking (at matched effort it is equal by
    # construction, and the matched-points table gives it).
    if tuning == "effort":
        return out
    flags, parts = [], []
    for i, axis in enumerate(hover.AXES):
        a, l, d = (m[f"noise-{c}"][axis][1].chattering for c in trio)
        flags.append(a < min(l, d))
        parts.append(
            f"U{i + 1}: ASMC {fmt(a)}, LQR {fmt(l)} ({fmt(l / a)}x), ADRC {fmt(d)} ({fmt(d / a)}x)"
        )
    out.append(
        claim(
            "(not claimed by the paper) ASMC spends the least effort under noise.",
            flags,
            f"total variation of U {during} under noise: " + "; ".join(parts) + ".",
        )
    )
    return out


def sat_claim(
    m: dict[str, dict[str, tuple[StepMetrics, CommandMetrics]]], window: tuple[float, float]
) -> Claim:
    """Remark 1: saturation in place of sgn suppresses the chattering (ASMC alone)."""
    flags, parts = [], []
    for axis in hover.AXES:
        sat, sgn = (m[k][axis][1].chattering for k in ("nominal-asmc", "sign-asmc_sign"))
        flags.append(sat < sgn)
        parts.append(f"{axis}: sgn {fmt(sgn)}, sat {fmt(sat)} ({fmt(sgn / sat)}x)")
    return Claim(
        "The saturation of Remark 1 suppresses the chattering of sgn(s).",
        _verdict(flags),
        f"total variation of U for t in [{window[0]:g}, "
        f"{window[1]:g}] s: " + "; ".join(parts) + ".",
    )


def offset_claim(
    m: dict[str, dict[str, tuple[StepMetrics, CommandMetrics]]], window: tuple[float, float]
) -> Claim:
    """Not the paper's: under a constant disturbance, integral action removes LQR's offset."""
    flags, parts = [], []
    for axis in hover.AXES:
        e = {
            c: m[f"offset-{c}"][axis][0].steady_state_error
            for c in ("asmc", "lqr", "lqr_int", "adrc")
        }
        flags.append(e["lqr_int"] < 0.01 * e["lqr"])
        parts.append(f"{axis}: " + ", ".join(f"{LABELS[c]} {fmt(v)}" for c, v in e.items()))
    return Claim(
        "(not the paper's) At matched effort, under a constant disturbance, LQR with "
        "integral action removes the offset that plain LQR keeps (to under 1 %).",
        _verdict(flags),
        f"max |e| for t in [{window[0]:g}, {window[1]:g}] s: " + "; ".join(parts) + ".",
    )


# --- the report ----------------------------------------------------------------------------------


def _markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(r) + " |" for r in rows
    ]


def bandwidth_lines(configs: dict[str, Config]) -> list[str]:
    """The old rule that tied the baselines to ASMC's sliding surface, with each channel's
    numbers."""
    c = configs["asmc"].params.c
    lqr, adrc = configs["lqr_bw"], configs["adrc_bw"]
    gains = laws.lqr.design(lqr)
    rows = []
    for i, axis in enumerate(hover.AXES):
        s = np.log(np.array(gains[i].poles)) / lqr.sample_time  # continuous equivalents
        wn = float(np.abs(s).max())
        zeta = float(-s.real.max() / np.abs(s[np.argmax(s.real)]))
        wc, wo = adrc.params.omega_c[i], adrc.params.omega_o[i]
        rows.append(
            [axis, fmt(c[i]), fmt(wn), fmt(zeta), fmt(wc), fmt(wc * BANDWIDTH_RATIO), fmt(wo)]
        )
    return [
        "The old rule (runs `*-lqr_bw`, `*-adrc_bw`; `lqr_bandwidth.toml`, "
        "`adrc_bandwidth.toml`): each baseline's nominal closed loop (hover linearization, true "
        "parameters) has the -3 dB bandwidth of ASMC's sliding motion e' = -c e, which is c "
        "rad/s. LQR: q_error = c^4, q_rate = 0, r = 1 on the commanded acceleration, a "
        "Butterworth pair at c rad/s. ADRC: omega_c = c / sqrt(sqrt(2) - 1), whose critically "
        "damped pair has its -3 dB bandwidth at c; observer omega_o = 10 omega_c. It matches the "
        "speed of tracking, not the rejection of disturbances: ASMC's reaching gains add a much "
        "faster loop (k/beta, e.g. k1/m = 429 1/s) that these baselines do not have, which is "
        "why it is not the comparison the verdicts rest on.",
        "",
        *_markdown_table(
            [
                "channel",
                "ASMC c [rad/s]",
                "LQR |s| [rad/s]",
                "LQR damping",
                "ADRC omega_c [rad/s]",
                "ADRC -3 dB [rad/s]",
                "ADRC omega_o [rad/s]",
            ],
            rows,
        ),
    ]


FRONT_HEADER = [
    "knob",
    "s",
    "stable",
    "max abs e_z [m]",
    "IAE z [m s]",
    "TV(U1) [N]",
    "RMS U1 [N]",
    "max abs e_phi [rad]",
    "IAE phi [rad s]",
    "TV(U2) [N]",
    "RMS U2 [N]",
    "offset: max abs e_z [m]",
]


def front_table(rows: list[dict]) -> list[list[str]]:
    """The rows of the report's front table, from the rows of `fronts.csv`."""
    out = []
    for r in rows:
        out.append(
            [
                fronts.KNOBS[r["knob"]].label if r["knob"] in fronts.KNOBS else r["knob"],
                fmt(r["scale_z"]),
                "yes" if r["stable"] else "no",
                fmt(r["max_e_z"]),
                fmt(r["iae_z"]),
                fmt(r["tv_U1"]),
                fmt(r["rms_U1"]),
                fmt(r["max_e_phi"]),
                fmt(r["iae_phi"]),
                fmt(r["tv_U2"]),
                fmt(r["rms_U2"]),
                fmt(r["offset_e_z"]),
            ]
        )
    return out


MATCH_HEADER = [
    "baseline",
    "matched",
    "channel",
    "s",
    "gains",
    "TV(U) [N]",
    "ASMC's TV(U)",
    "max abs e",
    "ASMC's max abs e",
    "on the front",
]


def _gains(cfg: Config, i: int) -> str:
    p = cfg.params
    if cfg.law == "lqr":
        g = f"q_error {fmt(p.q_error[i])}"
        return g + (f", q_integral {fmt(p.q_integral[i])}" if p.q_integral[i] else "")
    return f"omega_c {fmt(p.omega_c[i])}, omega_o {fmt(p.omega_o[i])}"


def match_table(rows: list[dict], asmc: dict, base: Config) -> list[list[str]]:
    """The rows of the report's table of matched points, from `matched.csv` (its ASMC row being
    `asmc`)."""
    out = []
    for r in rows:
        cfg = fronts.KNOBS[r["knob"]].config(base, [r[f"scale_{a}"] for a in hover.AXES])
        for i, a in enumerate(hover.AXES):
            reached = r[f"reached_{a}"]
            what = {"tv": "effort", "max_e": "tracking"}.get(r["quantity"], "bandwidth rule")
            out.append(
                [
                    LABELS[r["name"]],
                    what,
                    a,
                    fmt(r[f"scale_{a}"]),
                    _gains(cfg, i),
                    fmt(r[f"tv_U{i + 1}"]),
                    fmt(asmc[f"tv_U{i + 1}"]),
                    fmt(r[f"max_e_{a}"]),
                    fmt(asmc[f"max_e_{a}"]),
                    "matched" if reached else "closest stable point",
                ]
            )
    return out


def matched_rows(st: Study) -> list[dict]:
    out = []
    for name, m in st.matches.items():
        row = {"name": name, "quantity": m.quantity, **m.point.row()}
        row.update({f"reached_{a}": float(r) for a, r in zip(hover.AXES, m.reached)})
        out.append(row)
    return out


def report(
    st: Study,
    scenario: Scenario,
    plant_kind: str,
    seed: int,
    metrics: dict[str, dict[str, tuple[StepMetrics, CommandMetrics]]],
    front_rows: list[dict],
    match_rows: list[dict],
    asmc_row: dict,
) -> str:
    configs, base = st.configs, st.configs["asmc"]
    w = scenario.window
    klimit = fronts.asmc_k_limit(base)
    lines = [
        "# Section 4.1 of Huang et al. (2021), reproduced with the generated C",
        "",
        f"Scenario `{scenario.name}`: from rest, steps to z = 8 m and phi = theta = psi = 0.5 rad, "
        f"disturbances sin(t) on every channel, {scenario.duration:g} s at Ts = "
        f"{base.sample_time:g} s, on the {plant_kind} plant. Configuration "
        f"`{base.source}` (SHA-256 `{base.sha256()[:16]}`). Every controller is its generated C, "
        "compiled with gcc and flown in the batch loop in C (`asmcgen.batch`).",
        "",
        "Measurement noise (runs `noise-*`, Fig. 7): zero-mean white Gaussian, independent per "
        "signal and sample, seed " + str(seed) + ", the same sequence for every controller; "
        "sigma: "
        + ", ".join(f"{k} {v:g}" for k, v in NOISE_SIGMA.items())
        + " (m, rad, m/s, rad/s).",
        "",
        "## How the laws are compared",
        "",
        "A controller comparison means something only at equal cost. Each law has a trade-off "
        "front: one knob of aggressiveness swept, and at each point two numbers per channel, "
        f"tracking (max |e| for t in [{w[0]:g}, {w[1]:g}] s under the paper's sin(t) "
        "disturbances, no noise; IAE over the same window beside it) and effort (the total "
        "variation of the channel's command over the same window under the measurement noise "
        "above; the RMS of its fluctuation beside it, which at the lowest gains is mostly the "
        "slow answer to sin(t) and to large angle errors). Effort under noise is mostly each "
        "law's noise gain: how much of the sensor noise reaches the actuators, which is what wears "
        "motors and excites the frame; it says little about the effort of tracking itself.",
        "",
        "The knobs, each a common scale s of every channel (`fronts.csv` holds every point, all "
        "four channels):",
        "",
    ]
    for k in fronts.KNOBS.values():
        lines.append(f"- {k.label}: {k.what}.")
    lines += [
        "",
        f"ASMC's k is swept only where the sampled reaching dynamics contract, Ts k / beta < 2 "
        f"with the nominal beta in every channel: here s < {fmt(klimit)} (the altitude channel "
        f"binds), and the sweep stops at {fmt(fronts.ASMC_STABLE_MARGIN)} of that limit. Its "
        "sliding surface c is left at Table 2's values.",
        "",
        "Matched effort (runs `*-lqr`, `*-adrc`, `*-lqr_int`; shipped as `lqr.toml`, "
        "`adrc.toml`, `lqr_integral.toml`): on each baseline's front, per channel, the point with "
        "the total variation of ASMC at the paper's gains, interpolated between flown points and "
        "flown again until within 3 % (or the closest stable point where the front does not "
        "reach it, said in the table). Matched tracking (runs `*-lqr_trk`, `*-adrc_trk`): the "
        "point with ASMC's max |e| under sin(t), which says what effort each law needs to hold "
        "ASMC's tracking.",
        "",
        "## Fronts",
        "",
        "`tradeoff.png` plots every front per channel with the operating points of the runs "
        "marked. Altitude and roll (pitch and yaw in `fronts.csv`):",
        "",
        *_markdown_table(FRONT_HEADER, front_table(front_rows)),
        "",
        "## Matched points",
        "",
        *_markdown_table(MATCH_HEADER, match_table(match_rows, asmc_row, base)),
        "",
        *bandwidth_lines(configs),
        "",
        "## Verdicts on the paper's claims",
        "",
        "Each claim judged once per tuning of the baselines. At matched effort the total "
        "variation under noise, and at matched tracking the max |e| under sin(t), are equal by "
        "construction (the table of matched points gives them): no verdict rests on them.",
        "",
    ]
    for tuning, (where, _, _) in TUNINGS.items():
        lines += [f"### {where[0].upper()}{where[1:]}", ""]
        lines += [
            f"- **{c.verdict.capitalize()}:** {c.text} {c.evidence}"
            for c in claims(metrics, w, tuning)
        ]
        lines.append("")
    lines += ["### ASMC alone, and integral action", ""]
    for c in (sat_claim(metrics, w), offset_claim(metrics, w)):
        lines += [f"- **{c.verdict.capitalize()}:** {c.text} {c.evidence}"]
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
    lines += _markdown_table(
        ["run", "controller", "channel"] + [h for _, h in METRIC_COLUMNS], rows
    )
    lines += ["", "## Runs", ""]
    lines += [
        f"- `{key}`: {LABELS[key.split('-', 1)[1]]}, {EXPERIMENTS[key.split('-')[0]]}"
        for key in metrics
    ]
    lines += ["", "## Figures", ""] + [f"- `{name}`: {what}" for name, what in FIGURES]
    lines += [
        "",
        f"Sweep: fronts {st.seconds['fronts']:.1f} s, matching "
        f"{st.seconds['matching']:.1f} s, runs {st.seconds['runs']:.1f} s.",
    ]
    return "\n".join(lines) + "\n"


FIGURES = (
    ("fig3_beta_estimates.png", "ASMC's estimates of beta1..beta8 (Fig. 3)"),
    ("fig4_delta_estimates.png", "ASMC's estimates of delta1..delta4 (Fig. 4)"),
    ("fig5_commands.png", "control inputs of ASMC and the baselines at matched effort (Fig. 5)"),
    ("fig6_tracking.png", "tracking of ASMC and the baselines at matched effort (Fig. 6)"),
    ("fig7_noise.png", "the measurement noise (Fig. 7)"),
    ("fig8_tracking_noise.png", "tracking under measurement noise, at matched effort (Fig. 8)"),
    ("remark1_chattering.png", "ASMC's inputs with sat and with sgn (Remark 1)"),
    ("tradeoff.png", "every law's front per channel, the operating points of the runs marked"),
)
FIGURE_RUNS = ("asmc", "lqr", "adrc")  # the controllers of Figs. 5, 6 and 8


def estimate_figures(base: Config, asmc: Trajectory, out: Path) -> list[Path]:
    """Figs. 3 and 4 of the study: ASMC's estimates with the nominal values of CONFIG's vehicle
    (beta0 of the nominal vehicle) and the projection where CONFIG has one."""
    from . import plots

    section = base.law_sections.get("asmc")
    projection = plots.projection_bounds(section.as_dict() if section is not None else {})
    return [
        plots.estimates_figure(
            asmc,
            "beta",
            "ASMC: estimates of beta1..beta8 (cf. Fig. 3)",
            out / FIGURES[0][0],
            base.vehicle,
            projection,
        ),
        plots.estimates_figure(
            asmc,
            "delta",
            "ASMC: estimates of delta1..delta4 (cf. Fig. 4)",
            out / FIGURES[1][0],
            base.vehicle,
            projection,
        ),
    ]


def write_outputs(
    st: Study, scenario: Scenario, plant_kind: str, seed: int, out: Path
) -> dict[str, dict[str, tuple[StepMetrics, CommandMetrics]]]:
    """CSV per run, fronts.csv, matched.csv, figures and report.md into the (existing, empty)
    folder `out`."""
    from concurrent.futures import ProcessPoolExecutor

    from . import plots  # matplotlib is slow to import; only the figures need it

    # Written on two processes: formatting 20 001 rows is the slowest part of the study. The
    # metrics come from the same columns, which the CSV holds to 17 digits (the same doubles).
    columns = {run.key: run.trajectory.columns() for run in st.runs}
    with ProcessPoolExecutor(max_workers=2) as pool:
        list(
            pool.map(_write_columns, [(cols, out / f"{key}.csv") for key, cols in columns.items()])
        )
    metrics = {key: metrics_of(cols, scenario.window) for key, cols in columns.items()}
    asmc_row = {"name": "asmc", "quantity": "paper", **st.asmc_point.row()}
    asmc_row.update({f"reached_{a}": 1.0 for a in hover.AXES})
    fronts.write_front_csv(fronts.front_rows(st.fronts), out / "fronts.csv")
    fronts.write_front_csv([asmc_row] + matched_rows(st), out / "matched.csv")
    front_rows = fronts.read_front_csv(out / "fronts.csv")
    asmc_row, *match_rows = fronts.read_front_csv(out / "matched.csv")
    by = {r.key: r for r in st.runs}
    nominal = {LABELS[c]: by[f"nominal-{c}"].trajectory for c in FIGURE_RUNS}
    noisy = {LABELS[c]: by[f"noise-{c}"].trajectory for c in FIGURE_RUNS}
    asmc = by["nominal-asmc"].trajectory
    estimate_figures(st.base, asmc, out)
    plots.commands_figure(
        nominal,
        "Control inputs, baselines at matched effort (cf. Fig. 5)",
        out / FIGURES[2][0],
        scale_after=0.5,
        limits=(st.base.guards.u_min, st.base.guards.u_max),
    )
    plots.tracking_figure(
        nominal,
        "Tracking under sin(t) disturbances, baselines at matched effort (cf. Fig. 6)",
        out / FIGURES[3][0],
        scenario.bounds,
        scenario.window,
    )
    plots.noise_figure(
        asmc.t, st.noise, MEASUREMENT_FIELDS, "Measurement noise (cf. Fig. 7)", out / FIGURES[4][0]
    )
    plots.tracking_figure(
        noisy,
        "Tracking under measurement noise, baselines at matched effort (cf. Fig. 8)",
        out / FIGURES[5][0],
        scenario.bounds,
        scenario.window,
    )
    plots.commands_figure(
        {"sat(s/Phi)": asmc, "sgn(s)": by["sign-asmc_sign"].trajectory},
        "ASMC inputs with sat and with sgn (Remark 1)",
        out / FIGURES[6][0],
        scale_after=0.5,
        limits=(st.base.guards.u_min, st.base.guards.u_max),
    )
    plots.tradeoff_figure(
        tradeoff_fronts(front_rows),
        tradeoff_marks(match_rows, asmc_row),
        "Trade-off fronts: tracking under sin(t) against effort under noise",
        out / FIGURES[7][0],
    )
    (out / "report.md").write_text(
        report(st, scenario, plant_kind, seed, metrics, front_rows, match_rows, asmc_row),
        encoding="utf-8",
    )
    return metrics


def _per_channel(row: dict, prefix: str) -> np.ndarray:
    if prefix == "tv":
        return np.array([row[f"tv_U{i + 1}"] for i in range(4)])
    return np.array([row[f"{prefix}_{a}"] for a in hover.AXES])


def tradeoff_fronts(rows: list[dict]) -> dict[str, dict[str, np.ndarray]]:
    out = {}
    for name, k in fronts.KNOBS.items():
        mine = [r for r in rows if r["knob"] == name]
        out[k.label] = {
            "tv": np.array([_per_channel(r, "tv") for r in mine]).reshape(-1, 4),
            "max_e": np.array([_per_channel(r, "max_e") for r in mine]).reshape(-1, 4),
        }
    return out


def tradeoff_marks(
    match_rows: list[dict], asmc_row: dict
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    marks = {"ASMC, paper's gains": (_per_channel(asmc_row, "tv"), _per_channel(asmc_row, "max_e"))}
    for r in match_rows:
        if r["name"] in LABELS and r["name"] != "asmc":
            what = {"tv": "matched effort", "max_e": "matched tracking"}.get(
                r["quantity"], "bandwidth rule"
            )
            label = LABELS[r["name"]].split(",")[0] + f" ({what})"
            marks[label] = (_per_channel(r, "tv"), _per_channel(r, "max_e"))
    return marks

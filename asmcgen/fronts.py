"""Trade-off fronts: each law's tracking against its effort as one knob of aggressiveness sweeps,
every point flown as its generated C in the batch loop in C (`batch`).

A point is one configuration flown three times over the paper scenario:
- tracking: the paper's sin(t) disturbances, no noise; max |e| and IAE over the window;
- effort: the same with the study's seeded measurement noise; the total variation of each
  channel's command over the window, and the RMS of its fluctuation about its mean there. Under
  white noise this is mostly the law's noise gain: how much of the measurement noise reaches the
  command;
- offset: a constant disturbance of 1 (m/s^2, rad/s^2) on every channel; max |e| over the window,
  what integral action (or an estimated disturbance) removes and plain state feedback does not.

Knobs (`KNOBS`), each a common scale s of every channel at once (the channels are decoupled at
hover, so one flight gives a point of each channel's front):
- LQR: bandwidth w = s c (Table 2's c), q_error = w^4 against r = 1, q_rate = 0: a Butterworth
  pair at w; s = 1 is the old bandwidth rule. With integral action also q_integral = w^6 (`lqr`).
- ADRC: omega_c = s c / sqrt(sqrt(2) - 1), omega_o = 10 omega_c; s = 1 is the bandwidth rule.
- ASMC: a common scale s of the reaching gains k (Table 2), only where the sampled reaching
  dynamics contract, Ts k / beta < 2 in every channel (`laws.asmc.check`); and separately the
  boundary layer Phi = s 0.05 of sat(s/Phi), larger being the less aggressive.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import batch, laws
from .config import Config
from .errors import UserError
from .laws import asmc as asmc_law
from .laws import hover
from .laws import lqr as lqr_law
from .laws.adrc import BANDWIDTH_RATIO
from .laws.asmc import nominal_betas
from .laws.base import MEASUREMENT_FIELDS
from .sim import SCENARIOS, Trajectory, make_plant

# Remark 2: the paper shows its noise (Fig. 7) but gives no level. Zero-mean white Gaussian noise,
# independent per signal and sample, of the order of an AR.Drone 2.0's sonar altitude, its
# attitude estimate and its gyros; the same seeded sequence for every controller.
NOISE_SIGMA = {
    "z": 0.01,
    "phi": 0.005,
    "theta": 0.005,
    "psi": 0.005,  # m, rad
    "dz": 0.05,
    "dphi": 0.02,
    "dtheta": 0.02,
    "dpsi": 0.02,
}  # m/s, rad/s

# Disturbance per channel as (A, w, p) of A sin(w t + p): the paper's sin(t), and a constant 1.
DISTURBANCES = {"sin": (1.0, 1.0, 0.0), "offset": (1.0, 0.0, math.pi / 2)}
DIVERGED = 1e6  # |x| beyond this (m, rad) counts as diverged
ASMC_STABLE_MARGIN = 0.95  # the k sweep stops at this share of the stability limit 2 beta / Ts

_GOLDEN, _MIX1, _MIX2 = 0x9E3779B97F4A7C15, 0xBF58476D1CE4E5B9, 0x94D049BB133111EB


def measurement_noise(steps: int, seed: int) -> np.ndarray:
    """(steps + 1, 8) noise samples in the order of the measurement fields: exactly the sequence
    the batch loop's `trajectory` draws (splitmix64 from `seed`, Box-Muller), scaled by
    NOISE_SIGMA."""
    n = (steps + 1) * len(MEASUREMENT_FIELDS) * 2
    with np.errstate(over="ignore"):
        z = np.uint64(seed) + np.arange(1, n + 1, dtype=np.uint64) * np.uint64(_GOLDEN)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(_MIX1)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(_MIX2)
        z = z ^ (z >> np.uint64(31))
    u = ((z >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53
    u = u.reshape(steps + 1, len(MEASUREMENT_FIELDS), 2)
    g = np.sqrt(-2.0 * np.log(u[..., 0])) * np.cos(6.283185307179586 * u[..., 1])
    return g * sigma_vector()


def sigma_vector() -> np.ndarray:
    return np.array([NOISE_SIGMA[f] for f in MEASUREMENT_FIELDS])


# --- flying one configuration in C ---------------------------------------------------------------


class Flyer:
    """Flies configurations through the batch loop, each compiled once into `work`."""

    def __init__(self, work: Path, plant: str = "paper", seed: int = 1):
        self.work, self.plant, self.seed = Path(work), plant, seed
        self.scenario = SCENARIOS["paper"]
        self._runners: dict[str, tuple] = {}
        self._plants: dict[tuple, object] = {}

    def _runner(self, cfg: Config, estimates: bool):
        key = cfg.sha256() + cfg.name
        if key not in self._runners:
            # The library is cached in `work` under the hash of its sources, so a configuration
            # flown by another process of the study is not compiled again.
            runner = batch.BatchRunner(batch.sources(cfg, self.plant), self.work)
            self._runners[key] = (runner, [])
        runner, names = self._runners[key]
        if estimates and not names:
            names.extend(laws.build(cfg).state_names())
        return runner, tuple(names) if estimates else ()

    def _plant(self, cfg: Config):
        key = (cfg.vehicle, cfg.sample_time)
        if key not in self._plants:
            self._plants[key] = make_plant(cfg, self.scenario, self.plant)
        return self._plants[key]

    def fly(
        self, cfg: Config, disturbance: str = "sin", noisy: bool = False, estimates: bool = False
    ) -> Trajectory:
        """One run of the paper scenario; with `estimates`, the controller's state recorded."""
        runner, names = self._runner(cfg, estimates)
        steps = int(round(self.scenario.duration / cfg.sample_time))
        states = batch.PLANTS[self.plant].states
        nd = len(batch.PLANTS[self.plant].disturbances)
        dist = np.tile(DISTURBANCES[disturbance], (nd, 1))
        vehicle = np.array([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS])
        ref = self.scenario.reference(0.0)
        xs, us, est = runner.trajectory(
            steps,
            vehicle,
            dist,
            ref,
            len(states),
            sigma=sigma_vector() if noisy else None,
            seed=self.seed,
            n_estimates=len(names),
        )
        y = np.asarray(self._plant(cfg).measure.map(xs.shape[0])(xs.T)).T
        t = np.arange(steps + 1) * cfg.sample_time
        refs = np.tile(ref, (steps + 1, 1))
        noise = measurement_noise(steps, self.seed) if noisy else None
        return Trajectory(
            t, xs, y, refs, us, est, states, names, None if noise is None else y + noise
        )


# --- the figures of a point ----------------------------------------------------------------------


@dataclass(frozen=True)
class Point:
    """One configuration on a front: per channel z, phi, theta, psi."""

    knob: str
    scale: tuple[float, ...]  # per channel
    stable: bool
    max_e: tuple[float, ...]  # sin(t), no noise: max |e| over the window (m, rad)
    iae: tuple[float, ...]  # the same run: integral of |e| over the window
    tv: tuple[float, ...]  # with noise: total variation of U over the window (N)
    rms: tuple[float, ...]  # with noise: RMS of U - mean(U) over the window (N)
    offset_e: tuple[float, ...]  # constant offset, no noise: max |e| over the window

    def row(self) -> dict[str, float | str]:
        out: dict[str, float | str] = {"knob": self.knob, "stable": float(self.stable)}
        for i, a in enumerate(hover.AXES):
            out.update(
                {
                    f"scale_{a}": self.scale[i],
                    f"max_e_{a}": self.max_e[i],
                    f"iae_{a}": self.iae[i],
                    f"tv_U{i + 1}": self.tv[i],
                    f"rms_U{i + 1}": self.rms[i],
                    f"offset_e_{a}": self.offset_e[i],
                }
            )
        return out


def window_mask(t: np.ndarray, window: tuple[float, float]) -> np.ndarray:
    return (t >= window[0] - 1e-12) & (t <= window[1] + 1e-12)


def tracking(tr: Trajectory, window: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """max |e| and IAE (trapezoid) of z, phi, theta, psi over the window."""
    m = window_mask(tr.t, window)
    e = np.abs(tr.tracking_error()[m])
    iae = ((e[1:] + e[:-1]) * np.diff(tr.t[m])[:, None]).sum(axis=0) / 2
    return e.max(axis=0), iae


def effort(tr: Trajectory, window: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Total variation of U1..U4 over the window, and the RMS of their fluctuation there."""
    u = tr.u[window_mask(tr.t, window)]
    return np.abs(np.diff(u, axis=0)).sum(axis=0), u.std(axis=0)


def evaluate(flyer: Flyer, knob: str, scale, cfg: Config) -> Point:
    w = flyer.scenario.window
    scale = tuple(float(s) for s in np.broadcast_to(scale, (4,)))
    if laws.check(cfg):
        nan = (math.nan,) * 4
        return Point(knob, scale, False, nan, nan, nan, nan, nan)
    runs = [flyer.fly(cfg, "sin"), flyer.fly(cfg, "sin", noisy=True), flyer.fly(cfg, "offset")]
    stable = all(np.isfinite(r.x).all() and np.abs(r.x).max() < DIVERGED for r in runs)
    e, iae = tracking(runs[0], w)
    tv, rms = effort(runs[1], w)
    off, _ = tracking(runs[2], w)
    return Point(
        knob, scale, bool(stable), *(tuple(float(v) for v in a) for a in (e, iae, tv, rms, off))
    )


# --- the knobs -----------------------------------------------------------------------------------


def variant(base: Config, law: str, name: str, **params) -> Config:
    """`base`'s vehicle, step and guards under `law` with some of its parameters replaced."""
    cfg = laws.with_law(base, law, name)
    changed = replace(cfg.params, **{k: tuple(float(x) for x in v) for k, v in params.items()})
    return replace(cfg, law_sections={**cfg.law_sections, law: changed})


@dataclass(frozen=True)
class Knob:
    name: str  # e.g. "lqr"
    label: str  # for the figure and the report
    law: str
    what: str  # what the scale does, for the report
    aggressive: int  # +1: a larger scale is more aggressive; -1: less
    full: tuple[float, float, int]  # log10 of the first and last scale, number of points
    quick: tuple[float, float, int]

    def scales(self, base: Config, quick: bool) -> np.ndarray:
        lo, hi, n = self.quick if quick else self.full
        s = np.logspace(lo, hi, n)
        if self.name == "asmc_k":
            s = s[s <= asmc_k_limit(base) * ASMC_STABLE_MARGIN]
        return s

    def config(self, base: Config, scale) -> Config:
        s = np.broadcast_to(np.asarray(scale, dtype=float), (4,))
        asmc: asmc_law.Params = laws.with_law(base, "asmc").params
        c = np.asarray(asmc.c, dtype=float)
        if self.name in ("lqr", "lqr_int"):
            w = s * c
            return variant(
                base,
                "lqr",
                self.name,
                **lqr_law.bandwidth_weights(w, integral=self.name == "lqr_int"),
            )
        if self.name == "adrc":
            wc = s * c / BANDWIDTH_RATIO
            return variant(base, "adrc", "adrc", omega_c=wc, omega_o=10 * wc)
        if self.name == "asmc_k":
            return variant(base, "asmc", "asmc", k=s * np.asarray(asmc.k, dtype=float))
        if self.name == "asmc_phi":
            return variant(
                base,
                "asmc",
                "asmc",
                boundary_layer=s * np.asarray(asmc.boundary_layer, dtype=float),
            )
        raise ValueError(self.name)


KNOBS = {
    k.name: k
    for k in (
        Knob(
            "lqr",
            "LQR",
            "lqr",
            "bandwidth w = s c: q_error = w^4, r = 1",
            +1,
            (-0.5, 2.5, 13),
            (0.0, 2.5, 3),
        ),
        Knob(
            "lqr_int",
            "LQR + integral",
            "lqr",
            "bandwidth w = s c: q_error = w^4, q_integral = w^6, r = 1",
            +1,
            (-0.5, 2.5, 13),
            (0.0, 2.5, 3),
        ),
        Knob(
            "adrc",
            "ADRC",
            "adrc",
            "omega_c = s c / sqrt(sqrt(2) - 1), omega_o = 10 omega_c",
            +1,
            (-0.5, 2.0, 11),
            (-0.5, 2.0, 3),
        ),
        Knob(
            "asmc_k",
            "ASMC, scale of k",
            "asmc",
            "k = s k_paper (Table 2), while Ts k / beta < "
            f"{2 * ASMC_STABLE_MARGIN:g} in every channel",
            +1,
            (-2.0, 0.6, 11),
            (-2.0, 0.6, 3),
        ),
        Knob(
            "asmc_phi",
            "ASMC, boundary layer",
            "asmc",
            "Phi = s 0.05 in every channel",
            -1,
            (-1.0, 1.0, 9),
            (-1.0, 1.0, 3),
        ),
    )
}


def asmc_k_limit(base: Config) -> float:
    """The largest common scale of Table 2's k with Ts k / beta < 2 in every channel (nominal
    beta from [vehicle]): the stability limit of the sampled reaching dynamics."""
    cfg = laws.with_law(base, "asmc")
    k = np.asarray(cfg.params.k, dtype=float)
    betas = np.array([b for _, b in nominal_betas(cfg)])
    return float(np.min(2 * betas / (base.sample_time * k)))


# --- sweeps, in parallel -------------------------------------------------------------------------


def _evaluate_job(args) -> Point:
    work, plant, seed, knob, scale, cfg = args
    return evaluate(Flyer(Path(work), plant, seed), knob, scale, cfg)


def evaluate_many(
    jobs: list[tuple[str, object, Config]],
    work: Path,
    plant: str,
    seed: int,
    progress: Callable[[str], None],
    workers: int | None = None,
) -> list[Point]:
    """Every (knob, scale, configuration) flown, on `workers` processes (default: the cores)."""
    workers = workers or min(len(jobs), os.cpu_count() or 1)
    args = [(str(work), plant, seed, k, s, c) for k, s, c in jobs]
    out: list[Point] = []
    if workers <= 1:
        for i, a in enumerate(args):
            out.append(_evaluate_job(a))
            progress(f"  point {i + 1}/{len(args)}")
        return out
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for i, p in enumerate(pool.map(_evaluate_job, args)):
            out.append(p)
            if (i + 1) % 5 == 0 or i + 1 == len(args):
                progress(f"  point {i + 1}/{len(args)}")
    return out


def sweep(
    base: Config, work: Path, plant: str, seed: int, quick: bool, progress: Callable[[str], None]
) -> dict[str, list[Point]]:
    """knob name -> its points in the order of the scale."""
    jobs = [(k.name, s, k.config(base, s)) for k in KNOBS.values() for s in k.scales(base, quick)]
    progress(f"fronts: {len(jobs)} points of {len(KNOBS)} knobs")
    points = evaluate_many(jobs, work, plant, seed, progress)
    out: dict[str, list[Point]] = {k: [] for k in KNOBS}
    for p in points:
        out[p.knob].append(p)
    return out


# --- matching ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Match:
    knob: str
    quantity: str  # "tv" (matched effort), "max_e" (matched tracking) or
    # "bandwidth" (the old rule, s = 1)
    target: tuple[float, ...]  # ASMC's value per channel
    point: Point  # the flown matched configuration
    reached: tuple[bool, ...]  # per channel: within the front, not its closest end


def _interpolate(
    points: list[Point], quantity: str, channel: int, target: float
) -> tuple[float, bool]:
    """The scale where `quantity` of `channel` meets `target`, log-log linear between the two
    flown points around it; the closest stable end (and False) when no flown point lies beyond."""
    pts = sorted(
        (p.scale[channel], getattr(p, quantity)[channel])
        for p in points
        if p.stable and math.isfinite(getattr(p, quantity)[channel])
    )
    if not pts:
        raise UserError("no stable point on the front to match")
    s = np.log([a for a, _ in pts])
    v = np.log([max(b, 1e-300) for _, b in pts])
    lt = math.log(target)
    for i in range(len(pts) - 1):
        if (v[i] - lt) * (v[i + 1] - lt) <= 0 and v[i] != v[i + 1]:
            return float(math.exp(s[i] + (lt - v[i]) * (s[i + 1] - s[i]) / (v[i + 1] - v[i]))), True
    best = int(np.argmin(np.abs(v - lt)))
    return float(pts[best][0]), False


def match(
    base: Config,
    knob: str,
    quantity: str,
    target,
    front: list[Point],
    flyer: Flyer,
    tolerance: float = 0.03,
    rounds: int = 4,
) -> Match:
    """The point of `knob`'s front with ASMC's `quantity` per channel: interpolated between the
    flown points, flown, and refined with every flown point until each channel is within
    `tolerance` (or the front ends, said by `reached`)."""
    k = KNOBS[knob]
    flown = list(front)
    target = tuple(float(x) for x in target)
    point: Point | None = None
    reached: tuple[bool, ...] = (False,) * 4
    for _ in range(rounds):
        picks = [_interpolate(flown, quantity, i, target[i]) for i in range(4)]
        scale = tuple(p for p, _ in picks)
        reached = tuple(r for _, r in picks)
        point = evaluate(flyer, knob, scale, k.config(base, scale))
        flown.append(point)
        got = np.asarray(getattr(point, quantity)) / np.asarray(target) - 1
        if point.stable and all(abs(g) <= tolerance or not r for g, r in zip(got, reached)):
            break
    assert point is not None, "rounds >= 1 flies at least one point"
    return Match(knob, quantity, target, point, reached)


TEXT_COLUMNS = ("knob", "name", "quantity")


def front_rows(fronts: dict[str, list[Point]]) -> list[dict[str, float | str]]:
    return [p.row() for pts in fronts.values() for p in pts]


def write_front_csv(rows: list[dict[str, float | str]], path: Path) -> None:
    keys = list(rows[0])
    lines = [",".join(keys)]
    for r in rows:
        lines.append(
            ",".join(str(r[k]) if isinstance(r[k], str) else repr(float(r[k])) for k in keys)
        )
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def read_front_csv(path: Path) -> list[dict[str, float | str]]:
    lines = path.read_text(encoding="utf-8").splitlines()
    keys = lines[0].split(",")
    out = []
    for line in lines[1:]:
        vals = line.split(",")
        out.append({k: (v if k in TEXT_COLUMNS else float(v)) for k, v in zip(keys, vals)})
    return out

"""Monte Carlo campaigns: the configuration's scenario (its reference: steps, ramps, sinusoids,
waypoints; the paper's without [scenario]) flown by thousands of perturbed vehicles with the same
gains, to check the claim of a controller for "all kinds of quadrotors" under "severe parametric
uncertainties".

Every run's vehicle and disturbances are drawn in one place from one seeded generator, before
any work is split, so the results do not depend on how many workers (or which cluster) fly them.
Each block of runs is one call of the batch runner in C (`batch`).
"""

from __future__ import annotations

import io
import math
import os
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import batch, sim
from .atomic import write_file
from .config import Config
from .errors import UserError
from .plants import PLANTS
from .reference import Generator
from .sim import SCENARIOS, Scenario, scenario_of

# Table 1's parameters that a run may perturb (by default all of them); g (and Jr, kf, which only
# the rigid plant uses) stay.
PERTURBED = ("m", "L", "Jx", "Jy", "Jz", "kx", "ky", "kz", "f")
# Named sets for `--perturb`: issue 12's fleet campaign perturbs mass and inertia only.
PERTURB_PRESETS = {"all": PERTURBED, "mass-inertia": ("m", "Jx", "Jy", "Jz")}
AMPLITUDE = (0.0, 2.0)  # m/s^2 or rad/s^2
FREQUENCY = (0.5, 2.0)  # rad/s
# A run has diverged once |e| exceeds these (m, rad): sim.DIVERGENCE, for every flight alike.
DIVERGENCE = sim.DIVERGENCE
BLOCK = 128  # runs per call of the batch runner (a multiple of every lane width)
_GOLDEN = 0x9E3779B97F4A7C15  # the noise stream of run r starts at seed + r * this (mod 2^64)


@dataclass(frozen=True)
class Campaign:
    runs: int
    duration: float
    seed: int
    spread: float = 0.5
    plant: str = "paper"
    substeps: int = 1  # RK4 steps of the plant per sample
    simd: str = "auto"  # the lane loop's instruction set (batch.SIMD_CHOICES)
    noise: tuple = ()  # 8 deviations of the measurement noise; (): none
    perturbed: tuple[str, ...] = PERTURBED  # which of PERTURBED each run draws within +-spread
    scenario: str | None = None  # the name of the scenario flown; None: the configuration's own

    def noise_seed(self, first_run: int) -> int:
        """The noise stream of run `first_run` (the C loop adds the golden step per run)."""
        return (self.seed + _GOLDEN * first_run) % 2**64

    def steps(self, cfg: Config) -> int:
        return int(round(self.duration / cfg.sample_time))


def parse_perturb(text: str) -> tuple[str, ...]:
    """`--perturb`: a preset of PERTURB_PRESETS or a comma-separated subset of PERTURBED, in
    PERTURBED's order (so the draws of a set do not depend on how it was spelled)."""
    if text in PERTURB_PRESETS:
        return PERTURB_PRESETS[text]
    names = [n.strip() for n in text.split(",")]
    for n in names:
        if n not in PERTURBED:
            raise UserError(
                f"--perturb {text}: {n!r} is not a perturbable parameter; expected a comma-"
                f"separated subset of {','.join(PERTURBED)} or one of {', '.join(PERTURB_PRESETS)}"
            )
    if len(set(names)) != len(names):
        raise UserError(f"--perturb {text}: a parameter is named twice")
    return tuple(n for n in PERTURBED if n in names)


def sample(cfg: Config, c: Campaign) -> tuple[np.ndarray, np.ndarray]:
    """(vehicles (runs x len(VEHICLE_FIELDS)), disturbances (runs x channels x (A, w, p)))."""
    rng = np.random.default_rng(c.seed)
    nominal = np.array([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS])
    vehicles = np.tile(nominal, (c.runs, 1))
    idx = [batch.VEHICLE_FIELDS.index(f) for f in c.perturbed]
    vehicles[:, idx] *= rng.uniform(1 - c.spread, 1 + c.spread, (c.runs, len(idx)))
    nd = len(PLANTS[c.plant].disturbances)
    dist = np.empty((c.runs, nd, 3))
    dist[:, :, 0] = rng.uniform(*AMPLITUDE, (c.runs, nd))
    dist[:, :, 1] = rng.uniform(*FREQUENCY, (c.runs, nd))
    dist[:, :, 2] = rng.uniform(0.0, 2 * math.pi, (c.runs, nd))
    return vehicles, dist


def _fly_block(
    src: batch.Sources,
    cache: str,
    steps: int,
    window_start: int,
    vehicles: np.ndarray,
    dist: np.ndarray,
    ref: Generator | None = None,
    sigma=None,
    noise_seed: int = 0,
) -> np.ndarray:
    """One block of runs, in whatever process or cluster worker runs it (the runner is compiled
    from `src` into `cache` there if it is not already). `ref`: the scenario's reference, by
    default the paper's steps."""
    runner = batch.BatchRunner(src, Path(cache))
    return runner.run(
        steps,
        window_start,
        vehicles,
        dist,
        ref if ref is not None else _generator(SCENARIOS["paper"]),
        np.array(DIVERGENCE),
        sigma,
        noise_seed,
    )


@dataclass
class Results:
    campaign: Campaign
    vehicles: np.ndarray
    dist: np.ndarray
    out: np.ndarray
    seconds: float
    config_sha256: str
    bounds: tuple = SCENARIOS["paper"].bounds  # of the scenario flown
    window: tuple = SCENARIOS["paper"].window
    isa: str = "off"  # the instruction set the lane loop flew (batch.ISAS)
    scenario: str = "paper"  # the name of the scenario flown
    limits: tuple = ()  # [guards] (u_min, u_max) of U1..U4; (): unlimited

    def at_limit(self) -> np.ndarray:
        """runs x 4: the command reached its largest allowed magnitude, max(|u_min|, |u_max|)
        (a limit on the other side does not show in max |U|)."""
        max_u = np.stack([self.column(f"max_U{i}") for i in range(1, 5)], axis=1)
        if not self.limits:
            return np.zeros(max_u.shape, dtype=bool)
        reach = np.array([max(abs(lo), abs(hi)) for lo, hi in self.limits])
        return max_u >= reach

    def column(self, name: str) -> np.ndarray:
        return self.out[:, batch.OUT_FIELDS.index(name)]

    def block(self, prefix: str) -> np.ndarray:
        return np.stack(
            [self.column(f"{prefix}_{a}") for a in ("z", "phi", "theta", "psi")], axis=1
        )

    @property
    def diverged(self) -> np.ndarray:
        return self.column("diverged").astype(bool)

    def success(self) -> np.ndarray:
        """Not diverged, and within the scenario's tracking bounds over its window."""
        bounds = np.asarray(self.bounds)
        return ~self.diverged & np.all(self.block("max_e") <= bounds, axis=1)

    def save(self, path: Path) -> None:
        c = self.campaign
        buffer = io.BytesIO()
        np.savez_compressed(
            buffer,
            vehicles=self.vehicles,
            vehicle_fields=np.array(batch.VEHICLE_FIELDS),
            disturbances=self.dist,
            disturbance_channels=np.array(PLANTS[c.plant].disturbances),
            iae=self.block("iae"),
            final_error=self.block("final_e"),
            max_error=self.block("max_e"),
            max_U=np.stack([self.column(f"max_U{i}") for i in range(1, 5)], axis=1),
            diverged=self.diverged,
            success=self.success(),
            steps_flown=self.column("steps_flown").astype(np.int64),
            runs=c.runs,
            duration=c.duration,
            seed=c.seed,
            spread=c.spread,
            perturbed=np.array(c.perturbed),
            plant=c.plant,
            substeps=c.substeps,
            isa=self.isa,
            config_sha256=self.config_sha256,
            scenario=self.scenario,
            bounds=np.array(self.bounds),
            window=np.array(self.window),
            noise=np.array(c.noise, dtype=float),
        )
        write_file(Path(path), buffer.getvalue())  # the old file or the new, never half of one


def run(
    cfg: Config,
    c: Campaign,
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[float], None] | None = None,
    work: Path | None = None,
) -> Results:
    """Fly the campaign on `workers` local processes, or on the Dask cluster at `scheduler`.
    The batch runner is compiled into `work` (a temporary folder if None), where
    `worst_runs` finds it again."""
    if work is None:
        with tempfile.TemporaryDirectory(prefix="asmcgen-mc-") as tmp:
            return run(cfg, c, workers, scheduler, progress, Path(tmp))
    if c.plant != "paper":
        raise UserError(f"plant {c.plant!r}: Monte Carlo campaigns fly the paper plant only")
    vehicles, dist = sample(cfg, c)
    src = batch.sources(cfg, c.plant, c.substeps, c.simd)
    steps = c.steps(cfg)
    sc = scenario_of(cfg, c.scenario)
    ref = _generator(sc)
    window_start = int(math.ceil(sc.window[0] / cfg.sample_time - 1e-9))
    blocks = [
        (vehicles[i : i + BLOCK], dist[i : i + BLOCK], c.noise_seed(i))
        for i in range(0, c.runs, BLOCK)
    ]
    sigma = np.asarray(c.noise, dtype=float) if c.noise else None
    start = time.perf_counter()
    batch.BatchRunner(src, work)  # compile once, before the workers start
    results: list[np.ndarray] = []
    if scheduler:
        results[:] = _on_cluster(scheduler, src, steps, window_start, blocks, progress, ref, sigma)
    else:
        done_blocks: dict[int, np.ndarray] = {}
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {
                pool.submit(
                    _fly_block, src, str(work), steps, window_start, v, d, ref, sigma, ns
                ): i
                for i, (v, d, ns) in enumerate(blocks)
            }
            for done, fut in enumerate(as_completed(futures), 1):
                done_blocks[futures[fut]] = fut.result()
                if progress:
                    progress(done / len(blocks))
        results = [done_blocks[i] for i in range(len(blocks))]
    return Results(
        c,
        vehicles,
        dist,
        np.vstack([r for r in results if r is not None]),  # every block has answered
        time.perf_counter() - start,
        cfg.sha256(),
        tuple(sc.bounds),
        tuple(sc.window),
        "off" if c.noise else (src.isa or "off"),
        sc.name,
        cfg.guards.limits,
    )


def _generator(sc: Scenario) -> Generator:
    """The scenario's reference as the batch loop in C prints it."""
    if not isinstance(sc.reference, Generator):
        raise UserError(f"scenario {sc.name!r}: its reference is not a reference.Generator")
    return sc.reference


def _on_cluster(
    address: str,
    src: batch.Sources,
    steps: int,
    window_start: int,
    blocks,
    progress,
    ref=None,
    sigma=None,
) -> list[np.ndarray]:
    try:
        from distributed import Client
        from distributed import as_completed as completed_on_cluster
    except ImportError:
        raise UserError("--scheduler needs Dask: pip install 'asmcgen[dask]'") from None
    try:
        client = Client(address, timeout=10)
    except OSError as exc:
        raise UserError(f"--scheduler {address}: cannot reach the Dask scheduler: {exc}") from None
    with client:
        cache = os.path.join(tempfile.gettempdir(), "asmcgen-mc-cache")
        futures = [
            client.submit(
                _fly_block, src, cache, steps, window_start, v, d, ref, sigma, ns, pure=False
            )
            for v, d, ns in blocks
        ]
        index = {f.key: i for i, f in enumerate(futures)}
        results: dict[int, np.ndarray] = {}
        for done, fut in enumerate(completed_on_cluster(futures), 1):
            results[index[fut.key]] = fut.result()
            if progress:
                progress(done / len(blocks))
    return [results[i] for i in range(len(blocks))]


def worst_indices(r: Results, n: int) -> np.ndarray:
    """The n worst runs: the diverged ones first, then by total IAE."""
    return np.argsort(-r.block("iae").sum(axis=1) - 1e9 * r.diverged)[:n]


def worst_runs(cfg: Config, r: Results, work: Path, n: int = 3) -> dict[str, tuple]:
    """label -> (t, z/phi/theta/psi per sample, the final reference) of the n worst runs,
    re-flown by the runner that `run` compiled into `work`; a time-varying reference comes
    first, as "reference"."""
    c = r.campaign
    runner = batch.BatchRunner(batch.sources(cfg, c.plant, c.substeps, r.isa), work)
    t = np.arange(c.steps(cfg) + 1) * cfg.sample_time
    ref = _generator(scenario_of(cfg, c.scenario))
    samples = runner.reference(ref, t)[:, :4]
    out: dict[str, tuple] = {}
    if not ref.is_constant():  # the reference each run followed, beside the runs
        out["reference"] = (t, samples, samples[-1])
    for k in worst_indices(r, n):
        xs, _, _ = runner.trajectory(
            c.steps(cfg),
            r.vehicles[k],
            r.dist[k],
            ref,
            len(PLANTS[c.plant].states),
            np.asarray(c.noise) if c.noise else None,
            c.noise_seed(int(k)),
        )
        out[f"run {k}"] = (t, xs[:, [0, 2, 4, 6]], samples[-1])
    return out


def summary(r: Results, worst: int = 5) -> list[str]:
    c = r.campaign
    ok = r.success()
    iae = r.block("iae")
    steps = int(r.column("steps_flown").sum())
    lines = [
        f"{c.runs} runs x {c.duration:g} s ({steps:.3g} steps) in {r.seconds:.1f} s: "
        f"{steps / r.seconds:.3g} steps/s (batch loop: {r.isa}, "
        f"{batch.ISAS[r.isa][0]} vehicle{'s' if batch.ISAS[r.isa][0] > 1 else ''} per lane group)",
        f"{', '.join(c.perturbed)} within +-{100 * c.spread:g} % of [vehicle] (the rest "
        f"nominal); disturbances A in "
        f"{list(AMPLITUDE)}, w in {list(FREQUENCY)} rad/s, phase in [0, 2 pi); seed {c.seed}"
        + (f"; measurement noise sigma {', '.join(f'{x:g}' for x in c.noise)}" if c.noise else ""),
        f"success (no divergence, max |e| within the scenario's bounds for t >= "
        f"{r.window[0]:g} s): {ok.sum()} of {c.runs} ({100 * ok.mean():.1f} %); "
        f"diverged: {r.diverged.sum()}",
        "IAE per channel, median / 95th percentile / max:",
    ]
    for i, a in enumerate(("z", "phi", "theta", "psi")):
        q = np.percentile(iae[:, i], [50, 95, 100])
        lines.append(f"  {a:<6} {q[0]:.4g} / {q[1]:.4g} / {q[2]:.4g}")
    # a campaign judged a success while its rotors sit at their limits is not a margin
    lines.append(
        "max |U| per channel, median / max" + (" (limit), runs at the limit:" if r.limits else ":")
    )
    at = r.at_limit()
    for i in range(4):
        q = np.percentile(r.column(f"max_U{i + 1}"), [50, 100])
        limit = (
            f" ({max(abs(v) for v in r.limits[i]):.4g}), {at[:, i].sum()} of {c.runs}"
            if r.limits
            else ""
        )
        lines.append(f"  U{i + 1:<5} {q[0]:.4g} / {q[1]:.4g}{limit}")
    order = worst_indices(r, worst)
    lines.append(f"worst {len(order)} runs (by total IAE):")
    for k in order:
        v = dict(zip(batch.VEHICLE_FIELDS, r.vehicles[k]))
        drawn = ", ".join(f"{n} {v[n]:.3g}" for n in r.campaign.perturbed)  # what varied
        lines.append(f"  run {k}: {drawn}; IAE {iae[k].sum():.4g}; diverged {bool(r.diverged[k])}")
    return lines

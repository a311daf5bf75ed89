"""Closed-loop simulation: a plant integrated with RK4 at the controller's step, command held.

The controller is anything with `initialize()`, `step(y, ref) -> u` and `state()`: the Python
reference of a law or its generated C loaded through cffi.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import casadi as ca
import numpy as np

from .config import Config, ScenarioSection
from .errors import UserError
from .laws.base import COMMAND_FIELDS, MEASUREMENT_FIELDS, REFERENCE_FIELDS
from .model import rk4_step
from .plants import PLANTS
from .reference import Generator

# |e| of z (m), phi, theta, psi (rad) beyond which a flight has diverged: `simulate` stops
# there, the nominal flight of the design checks refuses, a Monte Carlo run counts as diverged
# (Assumption 2 needs |phi|, |theta| < pi/2).
DIVERGENCE = (50.0, 1.5, 1.5, 1.5)
AXES = ("z", "phi", "theta", "psi")
UNITS = ("m", "rad", "rad", "rad")


class Controller(Protocol):
    def initialize(self) -> None: ...
    def step(self, y: np.ndarray, ref: np.ndarray) -> np.ndarray: ...
    def state(self) -> np.ndarray: ...


@dataclass(frozen=True)
class Scenario:
    name: str
    duration: float  # s
    reference: Callable[[float], np.ndarray]  # t -> the 12 reference fields
    disturbance: Callable[[ca.SX], list]  # t -> accelerations of x, y, z, phi, theta, psi
    window: tuple[float, float]  # s, where the tracking bounds apply
    bounds: tuple[float, float, float, float]  # max |e| of z (m), phi, theta, psi (rad) there


# Section 4.1: from rest at 0 m and 0 rad, steps to 8 m and 0.5 rad on all three angles, with
# d_x = d_y = d_z = d_phi = d_theta = d_psi = sin(t), for 20 s.
SCENARIOS = {
    "paper": Scenario(
        "paper",
        20.0,
        Generator(step=(8.0, 0.5, 0.5, 0.5)),  # z_d = 8 m, phi_d = theta_d = psi_d = 0.5 rad
        lambda t: [ca.sin(t)] * 6,
        window=(10.0, 20.0),
        bounds=(0.02, 0.01, 0.01, 0.01),
    ),
}


def scenario_from(section: ScenarioSection) -> Scenario:
    """The Scenario of a validated `[scenario]` table: per channel the reference
    x_d = step + ramp t + A sin(w t) + the waypoints' blend with its two derivatives
    (`reference.Generator`), per disturbance channel D sin(W t)."""
    dist, dfreq = section.disturbance, section.disturbance_frequency
    start, end = section.window
    bz, bphi, btheta, bpsi = section.bounds
    reference = Generator(
        tuple(section.step),
        tuple(section.ramp),
        tuple(section.amplitude),
        tuple(section.frequency),
        tuple(tuple(row) for row in section.waypoints),
    )
    return Scenario(
        section.name,
        float(section.duration),
        reference,
        lambda t: [a * ca.sin(w * t) for a, w in zip(dist, dfreq)],
        (start, end),
        (bz, bphi, btheta, bpsi),
    )


def scenarios_of(cfg: Config) -> dict[str, Scenario]:
    """The scenarios a configuration can fly: the paper's, and its own (`[scenario]`, or every
    table of `[[scenario]]`)."""
    out = dict(SCENARIOS)
    sections: tuple[ScenarioSection, ...] = (cfg.scenario,) if cfg.scenario is not None else ()
    if cfg.scenarios and cfg.scenarios[0] == cfg.scenario:  # else `scenario` was replaced alone
        sections = cfg.scenarios
    for section in sections:
        sc = scenario_from(section)
        out[sc.name] = sc
    return out


def scenario_of(cfg: Config, name: str | None = None) -> Scenario:
    """The scenario named `name`, or by default the configuration's own (the first of several;
    the paper's when it has none)."""
    known = scenarios_of(cfg)
    if name is None:
        return known[cfg.scenario.name] if cfg.scenario is not None else SCENARIOS["paper"]
    if name not in known:
        raise UserError(f"--scenario {name}: unknown; {cfg.source} has " + ", ".join(sorted(known)))
    return known[name]


@dataclass(frozen=True)
class Plant:
    name: str
    states: tuple[str, ...]
    step: ca.Function  # (x, U, t) -> x(t + Ts)
    measure: ca.Function  # x -> the 8 measurement fields

    def x0(self) -> np.ndarray:
        return np.zeros(len(self.states))


def make_plant(cfg: Config, scenario: Scenario, kind: str = "paper", substeps: int = 1) -> Plant:
    """The registered plant `kind` (`plants.PLANTS`: the paper's model, eqs. 9 and 15, or the
    rigid body, eqs. 9 and 12-14) with the vehicle of `cfg`, stepped by RK4 at its sample time."""
    model = PLANTS[kind]
    t = ca.SX.sym("t")
    dist = ca.Function("d", [t], [ca.vertcat(*model.disturbance(scenario.disturbance(t)))])
    x = ca.SX.sym("x", len(model.states))
    return Plant(
        kind,
        model.states,
        rk4_step(model.model(cfg.vehicle), dist, cfg.sample_time, substeps),
        ca.Function("measure", [x], [model.measurement(x)]),
    )


@dataclass(frozen=True)
class Divergence:
    """Where a flight stopped: the first sample with a non-finite value or |e| beyond
    DIVERGENCE. `channel` names a tracked axis (z, phi, theta, psi), a plant state or a
    command (U1..U4)."""

    channel: str
    t: float  # s
    value: float  # |e| of the axis, or the non-finite value
    limit: float | None  # the threshold crossed; None for a non-finite value

    def describe(self) -> str:
        if self.limit is None:
            return f"{self.channel} is {self.value} at t = {self.t:g} s"
        unit = UNITS[AXES.index(self.channel)]
        return (
            f"|e_{self.channel}| = {self.value:.3g} {unit} at t = {self.t:g} s, beyond "
            f"{self.limit:g} {unit}"
        )


def _divergence(
    t: float, x: np.ndarray, states: tuple[str, ...], err: np.ndarray, u: np.ndarray, limit
) -> Divergence | None:
    """The first reason in (non-finite state, non-finite or runaway error, non-finite command)
    that sample t is beyond the flight, or None."""
    for name, value in zip(states, x):
        if not np.isfinite(value):
            return Divergence(name, t, float(value), None)
    for i, (e, lim) in enumerate(zip(err, limit)):
        if not np.isfinite(e):
            return Divergence(AXES[i], t, float(e), None)
        if not abs(e) <= lim:
            return Divergence(AXES[i], t, float(abs(e)), float(lim))
    for i, value in enumerate(u):
        if not np.isfinite(value):
            return Divergence(f"U{i + 1}", t, float(value), None)
    return None


@dataclass
class Trajectory:
    """Sampled closed loop: row k holds the values at t_k, the estimates being those held at t_k
    (the ones that computed u_k)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    ref: np.ndarray
    u: np.ndarray
    estimates: np.ndarray
    plant_states: tuple[str, ...]
    estimate_names: tuple[str, ...]
    y_measured: np.ndarray | None = None  # what the controller read, when noise was added to y
    stopped: Divergence | None = None  # why the flight ended early, if it did

    def columns(self) -> dict[str, np.ndarray]:
        cols = {"t": self.t}
        cols.update({f"x.{n}": self.x[:, i] for i, n in enumerate(self.plant_states)})
        cols.update({f"ref.{n}": self.ref[:, i] for i, n in enumerate(REFERENCE_FIELDS[:4])})
        cols.update({f"u.{n}": self.u[:, i] for i, n in enumerate(COMMAND_FIELDS)})
        cols.update({f"est.{n}": self.estimates[:, i] for i, n in enumerate(self.estimate_names)})
        if self.y_measured is not None:
            cols.update(
                {f"meas.{n}": self.y_measured[:, i] for i, n in enumerate(MEASUREMENT_FIELDS)}
            )
        return cols

    def tracking_error(self) -> np.ndarray:
        """e = x_d - x for z, phi, theta, psi, of the true (not the noisy) output."""
        return self.ref[:, :4] - self.y[:, :4]

    def max_tracking_error(self, window: tuple[float, float]) -> np.ndarray:
        """max |e| of z, phi, theta, psi for t in `window`."""
        m = (self.t >= window[0] - 1e-12) & (self.t <= window[1] + 1e-12)
        return np.abs(self.tracking_error()[m]).max(axis=0)

    def write_csv(self, path: Path) -> None:
        cols = self.columns()
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for row in zip(*cols.values()):
                w.writerow([repr(float(v)) for v in row])


def simulate(
    controller: Controller,
    plant: Plant,
    scenario: Scenario,
    sample_time: float,
    estimate_names: tuple[str, ...],
    progress: Callable[[float], None] | None = None,
    noise: np.ndarray | None = None,
    stop_beyond: tuple[float, ...] | None = None,
) -> Trajectory:
    """Fly `scenario`. `noise`, one row of 8 per sample, is added to the measurement the
    controller reads (Remark 2); the trajectory keeps the true output too. With `stop_beyond`
    (|e| limits of z, phi, theta, psi, e.g. DIVERGENCE) the flight stops at the first sample
    with a non-finite value or an error beyond them: the trajectory ends there (that sample
    included when it is finite) and `stopped` says where and why."""
    steps = int(round(scenario.duration / sample_time))
    if noise is not None and noise.shape != (steps + 1, len(MEASUREMENT_FIELDS)):
        raise ValueError(f"noise must be {(steps + 1, len(MEASUREMENT_FIELDS))}, got {noise.shape}")
    controller.initialize()
    x = plant.x0()
    nx, ne = len(x), len(controller.state())
    rec = {
        k: np.empty((steps + 1, n))
        for k, n in (
            ("x", nx),
            ("y", len(MEASUREMENT_FIELDS)),
            ("ref", len(REFERENCE_FIELDS)),
            ("u", len(COMMAND_FIELDS)),
            ("est", ne),
        )
    }
    t = np.arange(steps + 1) * sample_time
    stopped, rows = None, steps + 1
    for k in range(steps + 1):
        y = np.asarray(plant.measure(x), dtype=float).ravel()
        ref = scenario.reference(t[k])
        rec["est"][k] = controller.state()
        u = controller.step(y if noise is None else y + noise[k], ref)
        rec["x"][k], rec["y"][k], rec["ref"][k], rec["u"][k] = x, y, ref, u
        if stop_beyond is not None:
            with np.errstate(invalid="ignore"):  # inf - inf is judged, not warned about
                err = ref[:4] - y[:4]
            stopped = _divergence(float(t[k]), x, plant.states, err, u, stop_beyond)
            if stopped is not None:
                finite = all(np.isfinite(rec[key][k]).all() for key in rec)
                rows = k + 1 if finite or k == 0 else k
                break
        if k < steps:
            x = np.asarray(plant.step(x, u, t[k]), dtype=float).ravel()
        if progress is not None and k % 1000 == 0:
            progress(k / steps)
    rec = {key: a[:rows] for key, a in rec.items()}
    return Trajectory(
        t[:rows],
        rec["x"],
        rec["y"],
        rec["ref"],
        rec["u"],
        rec["est"],
        plant.states,
        estimate_names,
        None if noise is None else rec["y"] + noise[:rows],
        stopped,
    )

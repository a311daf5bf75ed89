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


def _paper_reference(t: float) -> np.ndarray:
    ref = np.zeros(len(REFERENCE_FIELDS))
    ref[:4] = (8.0, 0.5, 0.5, 0.5)  # steps to z_d = 8 m, phi_d = theta_d = psi_d = 0.5 rad
    return ref


# Section 4.1: from rest at 0 m and 0 rad, steps to 8 m and 0.5 rad on all three angles, with
# d_x = d_y = d_z = d_phi = d_theta = d_psi = sin(t), for 20 s.
SCENARIOS = {
    "paper": Scenario(
        "paper",
        20.0,
        _paper_reference,
        lambda t: [ca.sin(t)] * 6,
        window=(10.0, 20.0),
        bounds=(0.02, 0.01, 0.01, 0.01),
    ),
}


def scenario_from(section: ScenarioSection) -> Scenario:
    """The Scenario of a validated `[scenario]` table: per channel the reference
    x_d = step + ramp t + A sin(w t) with its two derivatives, per disturbance channel
    D sin(W t)."""
    step, ramp = np.asarray(section.step), np.asarray(section.ramp)
    amp, freq = np.asarray(section.amplitude), np.asarray(section.frequency)
    dist, dfreq = section.disturbance, section.disturbance_frequency
    start, end = section.window
    bz, bphi, btheta, bpsi = section.bounds

    def reference(t: float) -> np.ndarray:
        ref = np.zeros(len(REFERENCE_FIELDS))
        s, c = np.sin(freq * t), np.cos(freq * t)
        ref[0:4] = step + ramp * t + amp * s
        ref[4:8] = ramp + amp * freq * c
        ref[8:12] = -amp * freq**2 * s
        return ref

    return Scenario(
        section.name,
        float(section.duration),
        reference,
        lambda t: [a * ca.sin(w * t) for a, w in zip(dist, dfreq)],
        (start, end),
        (bz, bphi, btheta, bpsi),
    )


def scenarios_of(cfg: Config) -> dict[str, Scenario]:
    """The scenarios a configuration can fly: the paper's, and its own `[scenario]`."""
    out = dict(SCENARIOS)
    if cfg.scenario is not None:
        own = scenario_from(cfg.scenario)
        out[own.name] = own
    return out


def scenario_of(cfg: Config, name: str | None = None) -> Scenario:
    """The scenario named `name`, or by default the configuration's own (the paper's when it
    has none)."""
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
) -> Trajectory:
    """Fly `scenario`. `noise`, one row of 8 per sample, is added to the measurement the
    controller reads (Remark 2); the trajectory keeps the true output too."""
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
    for k in range(steps + 1):
        y = np.asarray(plant.measure(x), dtype=float).ravel()
        ref = scenario.reference(t[k])
        rec["est"][k] = controller.state()
        u = controller.step(y if noise is None else y + noise[k], ref)
        rec["x"][k], rec["y"][k], rec["ref"][k], rec["u"][k] = x, y, ref, u
        if k < steps:
            x = np.asarray(plant.step(x, u, t[k]), dtype=float).ravel()
        if progress is not None and k % 1000 == 0:
            progress(k / steps)
    return Trajectory(
        t,
        rec["x"],
        rec["y"],
        rec["ref"],
        rec["u"],
        rec["est"],
        plant.states,
        estimate_names,
        None if noise is None else rec["y"] + noise,
    )

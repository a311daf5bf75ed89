"""The registry of plants: the vehicle models the closed loops fly.

Each entry declares its model once, as a right-hand side over the vehicle's fields; the
simulator (`sim.make_plant`) evaluates it with the numbers of [vehicle], and the batch loop in C
(`batch`) prints it with the vehicle as run-time symbols. Adding a plant means adding one entry.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca

from .config import Vehicle
from .model import (
    PAPER_STATES,
    RIGID_STATES,
    paper_measurement,
    paper_xdot,
    rigid_body_measurement,
    rigid_body_xdot,
    rotor_saturation,
)
from .registry import Registry

# The disturbance channels of a scenario, in its order: accelerations along x, y, z and of the
# three Euler angles.
DISTURBANCE_CHANNELS = ("x", "y", "z", "phi", "theta", "psi")


@dataclass(frozen=True)
class PlantModel:
    """A plant: its states, x' = f(vehicle, x, U, d), and the C API's measurement of x."""

    name: str
    title: str  # in the batch runner's comment
    states: tuple[str, ...]
    xdot: Callable[[Vehicle, ca.SX, ca.SX, ca.SX], ca.SX]  # vehicle fields numbers or symbols
    measurement: Callable[[ca.SX], ca.SX]  # x -> z, phi, theta, psi, dz, ..., dpsi
    disturbances: tuple[str, ...]  # the channels d it takes, in its order
    doc: str = ""  # for the command line's help

    def model(self, v: Vehicle) -> ca.Function:
        """(x, U, d) -> dx/dt with the numbers of `v`; the rotors deliver U only within their
        range when [vehicle] gives one (`model.rotor_saturation`)."""
        x = ca.SX.sym("x", len(self.states))
        U = ca.SX.sym("U", 4)
        d = ca.SX.sym("d", len(self.disturbances))
        return ca.Function(
            f"{self.name}_model",
            [x, U, d],
            [self.xdot(v, x, rotor_saturation(v, U), d)],
            ["x", "U", "d"],
            ["xdot"],
        )

    def disturbance(self, channels: list) -> list:
        """The plant's share of a scenario's six disturbance channels."""
        return [channels[DISTURBANCE_CHANNELS.index(c)] for c in self.disturbances]


PLANTS: Registry[PlantModel] = Registry(
    "plant",
    (
        PlantModel(
            "paper",
            "paper's model, eqs. (9) and (15)",
            PAPER_STATES,
            paper_xdot,
            paper_measurement,
            ("z", "phi", "theta", "psi"),
            f"eqs. (9), (15), states {','.join(PAPER_STATES)}",
        ),
        PlantModel(
            "rigid",
            "rigid-body model, eqs. (9) and (12)-(14)",
            RIGID_STATES,
            rigid_body_xdot,
            rigid_body_measurement,
            DISTURBANCE_CHANNELS,
            f"eqs. (9), (12)-(14), states {','.join(RIGID_STATES)}",
        ),
    ),
)

"""The law interface: what every control law hands to the code generator and to the simulator.

A law is a `Program`: an ordered list of named scalar statements over symbolic inputs, written the
way the paper writes its equations (`s1 = c1 e_z + de_z`, then `U1 = ...`). Every law reads the
same measurement and reference and writes the same command; only its state arrays differ.

The same `Program` serves two readers:
- the code generator prints each statement as one line of C, so the emitted code follows the paper;
- `Program.function()` inlines the statements into one CasADi function, the reference that the
  generated C is checked against.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

if TYPE_CHECKING:
    from .. import config
    from ..config import Config

# The public C API, shared by every law. Units: m, rad and their time derivatives (Euler-angle
# rates, as in eq. 15); U1 in N, U2..U4 as in eqs. (11), (15).
MEASUREMENT_FIELDS = ("z", "phi", "theta", "psi", "dz", "dphi", "dtheta", "dpsi")
REFERENCE_FIELDS = MEASUREMENT_FIELDS + ("ddz", "ddphi", "ddtheta", "ddpsi")
COMMAND_FIELDS = ("U1", "U2", "U3", "U4")


# Typed references to what a law reads and writes. The law layer knows no C: the renderer alone
# spells them (`y->z`, `state->beta[0]`, or the locals of the non-finite guard).
@dataclass(frozen=True)
class MeasurementField:
    field: str


@dataclass(frozen=True)
class ReferenceField:
    field: str


@dataclass(frozen=True)
class CommandField:
    field: str


@dataclass(frozen=True)
class StateElement:
    array: str
    index: int


Input = MeasurementField | ReferenceField | StateElement
Target = CommandField | StateElement


@dataclass(frozen=True)
class StateArray:
    """An array in the law's state struct, e.g. `beta[8]`, with a readable name per element."""

    name: str
    element_names: tuple[str, ...]
    initial: tuple[float, ...]
    doc: str


@dataclass(frozen=True)
class Constant:
    sym: ca.SX
    value: float
    doc: str

    @property
    def name(self) -> str:
        return self.sym.name()


@dataclass(frozen=True)
class Section:
    """A heading in the emitted code, e.g. the channel and the equations it implements."""

    title: str


@dataclass(frozen=True)
class Let:
    """A named intermediate value: `const real NAME = EXPR;`."""

    sym: ca.SX
    expr: ca.SX
    doc: str


@dataclass(frozen=True)
class Assign:
    """A write to a command field or to an element of the next state."""

    target: Target
    expr: ca.SX
    doc: str


@dataclass(frozen=True)
class Flag:
    """`if (EXPR) status |= NAME_STATUS_BIT;`: a guard reporting that it acted."""

    bit: str
    expr: ca.SX
    doc: str


Statement = Section | Let | Assign | Flag

# The status bits a step can return, named NAME_STATUS_<bit> in the generated header.
STATUS_BITS = {
    # (kept short enough to sit beside their #define within the line limit)
    "NONFINITE": (1, "a non-finite input or result: state untouched, last command held"),
    "TILT_FLOOR": (2, "|cos(phi) cos(theta)| below the floor was clamped (Assumption 2)"),
    "SATURATED": (4, "a command was clamped to its limits"),
}


@dataclass(frozen=True)
class Finding:
    """A design check's objection to a configuration: the key to change and why, with numbers."""

    key: str
    message: str
    severity: str = "error"  # "error": refuses a strict configuration; "warning": only warns


@dataclass(frozen=True)
class Law:
    """A control law as the registry (`laws.LAWS`) knows it: adding a law means one module that
    defines one of these, and its registration."""

    name: str  # `law = "NAME"`, and its section [NAME]
    title: str  # the first line of the emitted C
    params: type[config.Section]  # the dataclass of [NAME]: its keys, types, defaults and checks
    build: Callable[[Config], Program]  # the configured law as a Program
    check: Callable[[Config], list[Finding]]  # design checks at the configured step
    # whether the closed loop must meet the scenario's tracking bounds (`asmcgen sil`, (c)):
    # they are what the paper claims for ASMC; a baseline's tracking is only reported
    meets_scenario_bounds: bool = False


class Program:
    """A control law as straight-line symbolic statements. Laws build one; nothing else does."""

    def __init__(self, title: str, states: Sequence[StateArray]):
        self.title = title
        self.states = tuple(states)
        self.constants: list[Constant] = []
        self.statements: list[Statement] = []
        self._names: set[str] = set()
        # Every free symbol a statement may read, by its name: the renderer spells each.
        self.inputs: dict[str, Input] = {}
        self.y = {
            f: self._input(f"measurement:{f}", MeasurementField(f)) for f in MEASUREMENT_FIELDS
        }
        self.ref = {f: self._input(f"reference:{f}", ReferenceField(f)) for f in REFERENCE_FIELDS}
        self.state = {
            a.name: [self._input(n, StateElement(a.name, i)) for i, n in enumerate(a.element_names)]
            for a in self.states
        }
        self._command: dict[str, ca.SX] = {}
        self._next: dict[tuple[str, int], ca.SX] = {}

    def _sym(self, name: str) -> ca.SX:
        if name in self._names:
            raise ValueError(f"name {name!r} used twice in one program")
        self._names.add(name)
        return ca.SX.sym(name)

    def _input(self, name: str, ref: Input) -> ca.SX:
        self.inputs[name] = ref
        return self._sym(name)

    # --- building ---------------------------------------------------------------------------
    def constant(self, name: str, value: float, doc: str) -> ca.SX:
        c = Constant(self._sym(name), float(value), doc)
        self.constants.append(c)
        return c.sym

    def section(self, title: str) -> None:
        self.statements.append(Section(title))

    def let(self, name: str, expr: ca.SX, doc: str = "") -> ca.SX:
        s = self._sym(name)
        self.statements.append(Let(s, ca.SX(expr), doc))
        return s

    def command(self, field: str, expr: ca.SX, doc: str = "") -> None:
        if field not in COMMAND_FIELDS or field in self._command:
            raise ValueError(f"command {field!r} unknown or assigned twice")
        self._command[field] = ca.SX(expr)
        self.statements.append(Assign(CommandField(field), ca.SX(expr), doc))

    def flag(self, bit: str, condition: ca.SX, doc: str = "") -> None:
        """Set status bit `bit` (a key of STATUS_BITS) when `condition` is nonzero."""
        if bit not in STATUS_BITS:
            raise ValueError(f"unknown status bit {bit!r}")
        self.statements.append(Flag(bit, ca.SX(condition), doc))

    def limit_commands(self, limits: Sequence[tuple[float, float]]) -> None:
        """Clamp every command to its (min, max), flagging SATURATED when a clamp acts."""
        if not limits:
            return
        out: list[Statement] = []
        for st in self.statements:
            if not (isinstance(st, Assign) and isinstance(st.target, CommandField)):
                out.append(st)
                continue
            field = st.target.field
            i = COMMAND_FIELDS.index(field)
            lo = self.constant(f"{field}_min", limits[i][0], "command limit (guards.u_min)")
            hi = self.constant(f"{field}_max", limits[i][1], "command limit (guards.u_max)")
            raw = self._sym(f"{field}_raw")
            clamped = self._sym(f"{field}_limited")
            out += [
                Let(raw, st.expr, st.doc),
                Let(clamped, ca.fmin(hi, ca.fmax(lo, raw)), "within its limits"),
                Flag("SATURATED", clamped != raw, f"{field} was outside its limits"),
                Assign(st.target, clamped, ""),
            ]
            self._command[field] = clamped
        self.statements = out

    def update(self, array: str, index: int, expr: ca.SX, doc: str = "") -> None:
        """The value element `index` of state array `array` holds at the next step."""
        if (array, index) in self._next:
            raise ValueError(f"state {array}[{index}] updated twice")
        self._next[(array, index)] = ca.SX(expr)
        self.statements.append(Assign(StateElement(array, index), ca.SX(expr), doc))

    # --- reading ----------------------------------------------------------------------------
    def state_names(self) -> tuple[str, ...]:
        """A name per element of the concatenated state arrays, e.g. beta1_hat..delta4_hat."""
        return tuple(n for a in self.states for n in a.element_names)

    def state_size(self) -> int:
        return len(self.state_names())

    def initial_state(self) -> np.ndarray:
        return np.concatenate([np.asarray(a.initial, dtype=float) for a in self.states])

    def thrust_tilt(self, cos_floor: float) -> ca.SX:
        """cos(phi) cos(theta), the vertical share of the thrust (eqs. 9, 18), as a named value
        computed first (its two calls then happen before any other value is live). With a
        positive `cos_floor`, |tilt| is kept at or above it, with status bit TILT_FLOOR, so that
        dividing by it stays finite near phi or theta = pi/2 (Assumption 2)."""
        tilt = self.let(
            "tilt",
            ca.cos(self.y["phi"]) * ca.cos(self.y["theta"]),
            "cos(phi) cos(theta), the vertical share of the thrust (eqs. 9, 18)",
        )
        if cos_floor <= 0:
            return tilt
        floor = self.constant("cos_floor", cos_floor, "floor of |cos(phi) cos(theta)| (guards)")
        self.flag("TILT_FLOOR", ca.fabs(tilt) < floor, "Assumption 2 violated")
        return self.let(
            "tilt_floored",
            ca.copysign(ca.fmax(ca.fabs(tilt), floor), tilt),
            "the tilt, at least cos_floor in magnitude",
        )

    def symbols_used(self) -> set[str]:
        """Names of every symbol some statement reads."""
        exprs = [st.expr for st in self.statements if not isinstance(st, Section)]
        return {v.name() for e in exprs for v in ca.symvar(e)}

    def parameter_values(self) -> np.ndarray:
        return np.array([c.value for c in self.constants])

    def function(self, name: str = "law") -> ca.Function:
        """The whole step as one CasADi function:
        (y[8], ref[12], x[n], p[m]) -> (u[4], x_next[n]), x the state arrays concatenated and
        p the constants' values (`parameter_values()`). The constants stay symbolic so that
        CasADi cannot fold them into other constants: the function does exactly the arithmetic
        of the emitted C, operation for operation."""
        missing = [f for f in COMMAND_FIELDS if f not in self._command]
        if missing:
            raise ValueError(f"program assigns no command {missing}")
        syms: list[ca.SX] = []
        vals: list[ca.SX] = []
        for st in self.statements:  # inline each named value into what follows
            if isinstance(st, Let):
                vals.append(ca.substitute([st.expr], syms, vals)[0] if syms else st.expr)
                syms.append(st.sym)

        def inline(e: ca.SX) -> ca.SX:
            return ca.substitute([e], syms, vals)[0]

        u = ca.vertcat(*[inline(self._command[f]) for f in COMMAND_FIELDS])
        x = ca.vertcat(*[s for a in self.states for s in self.state[a.name]])
        x_next = ca.vertcat(
            *[
                inline(self._next.get((a.name, i), self.state[a.name][i]))
                for a in self.states
                for i in range(len(a.element_names))
            ]
        )
        y = ca.vertcat(*self.y.values())
        ref = ca.vertcat(*self.ref.values())
        p = ca.vertcat(*[c.sym for c in self.constants])
        return ca.Function(
            name, [y, ref, x, p], [u, x_next], ["y", "ref", "x", "p"], ["u", "x_next"]
        )


class ReferenceController:
    """The Python reference: the program's CasADi function stepped with numpy, holding the state."""

    def __init__(self, program: Program):
        self.function = program.function()
        self.p = program.parameter_values()
        self.x0 = program.initial_state()
        self.x = self.x0.copy()

    def initialize(self) -> None:
        self.x = self.x0.copy()

    def step(self, y: np.ndarray, ref: np.ndarray) -> np.ndarray:
        u, x_next = self.function(y, ref, self.x, self.p)
        self.x = np.asarray(x_next, dtype=float).ravel()
        return np.asarray(u, dtype=float).ravel()

    def state(self) -> np.ndarray:
        return self.x.copy()

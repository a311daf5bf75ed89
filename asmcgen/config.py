"""Configuration: TOML loading, a small declarative schema, validation, and the shipped defaults.

This room knows nothing of control laws or code generation. Every section of the file is one
frozen dataclass (`@section`, keys declared with `key`); the parser's schema is derived from it.
A law brings its own params class and `parse` validates it next to the common keys, so a
configuration is either entirely valid (every value and every pair of values checked at load
time) or refused with one message naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import os
import re
import stat
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass, replace
from importlib import resources
from pathlib import Path
from typing import (
    Any,
    Generic,
    Self,
    TypeVar,
    cast,
    dataclass_transform,
    get_args,
    get_origin,
    get_type_hints,
    overload,
)

from . import cnames
from .errors import UserError

PRECISIONS = ("double", "float")

# The names a `name` cannot take (C keywords, reserved identifiers, the headers and the
# firmware's files and symbols) are found by `cnames.refusal`, from the sources themselves.
# C99 guarantees 31 significant characters in an external identifier: NAME_initialize must fit.
MAX_NAME_LENGTH = 31 - len("_initialize")
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
# A configuration is a page of text: anything larger is not one (and /dev/zero never ends).
MAX_CONFIG_BYTES = 1 << 20
# The range of a normal C float (FLT_MIN, FLT_MAX): with precision = "float", a constant outside
# it prints as a literal that overflows to infinity or flushes to zero or a subnormal.
FLT_MIN = float.fromhex("0x1p-126")  # 1.17549435e-38
FLT_MAX = float.fromhex("0x1.fffffep+127")  # 3.40282347e+38
# The shortest step accepted: every flight, the design check's included, takes duration / step
# steps.
MIN_SAMPLE_TIME = 1e-5
# The longest: 10 Hz, and every flight (the paper's 20 s included) is many steps.
MAX_SAMPLE_TIME = 0.1
# The most steps a scenario may take (10^7: 5.6 h at 500 Hz; the design check flies it all).
MAX_SCENARIO_STEPS = 10**7


# --- declaring a section -------------------------------------------------------------------------
#
# A section of the file is one frozen dataclass: each of its keys is a dataclass field declared
# with `key(...)`, its type the annotation (float: a number; tuple[float, ...]: a list of `length`
# numbers; tuple[tuple[float, ...], ...]: rows of `length` numbers; bool; str: one of `choices`,
# or a C identifier without them), its default the
# dataclass default (none: the key is required), and its unit and meaning the doc. The parser's
# schema is derived from the class (`schema`), so a key's name and default exist in one place.

_KEY = "asmcgen.key"


@dataclass(frozen=True)
class _Key:
    """What `key` records in a dataclass field's metadata."""

    doc: str
    length: int
    domain: str
    choices: tuple[str, ...] | None
    name: str | None


def key(
    doc: str,
    *,
    default: Any = MISSING,
    length: int = 0,
    domain: str = "any",
    choices: tuple[str, ...] | None = None,
    name: str | None = None,
) -> Any:
    """A key of a section. doc: unit first, then meaning. length: of a list. domain: "any",
    "positive" or "nonnegative" (each number). choices: the values of a str key (without them a
    str is a C identifier). name: the key in the file when it is not a Python identifier
    (`lambda`)."""
    assert domain in ("any", "positive", "nonnegative"), domain
    # a declaration's own slip (an empty default: the list is optional)
    if length and default not in (MISSING, ()) and len(default) != length:
        raise TypeError(f"key {doc!r}: a default of {len(default)} values for a list of {length}")
    return dataclasses.field(
        default=default, metadata={_KEY: _Key(doc, length, domain, choices, name)}
    )


_S = TypeVar("_S")


@overload
def section(cls: type[_S], /) -> type[_S]: ...
@overload
def section(*, kw_only: bool = ...) -> Callable[[type[_S]], type[_S]]: ...
@dataclass_transform(
    frozen_default=True, kw_only_default=True, field_specifiers=(key, dataclasses.field)
)
def section(cls: Any = None, /, *, kw_only: bool = True) -> Any:
    """The class decorator of a section: a frozen dataclass whose `key` fields are its keys,
    constructed by keyword (so keys are declared in the order the documentation reads)."""

    def wrap(c: type[_S]) -> type[_S]:
        return dataclass(frozen=True, kw_only=kw_only)(c)

    return wrap if cls is None else wrap(cls)


class Section:
    """The base of every section: its paired-value checks, and its values keyed as in the file."""

    def validate(self, source: str, prefix: str) -> Self:
        """The checks that involve more than one value of the section (min below max, a window
        inside the flight), run by `parse_section` at load time; a section whose default depends
        on another value returns itself with that value resolved. Raises `UserError` with one
        line naming `source` and the key."""
        return self

    def as_dict(self) -> dict[str, Any]:
        """The section's keys and values as the file spells them."""
        return {k: getattr(self, a) for k, a in _attributes(type(self)).items()}


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


REQUIRED: Any = _Required()  # the default of a key that has none


@dataclass(frozen=True)
class Field:
    """One key of a section as the parser sees it, derived from the section's dataclass.

    kind: "real" (one number), "reals" (a list of `length` numbers), "rows" (a list of lists of
    `length` numbers each), "choice" (one of `choices`), "identifier" (a C identifier),
    "boolean". domain: "any", "positive" or "nonnegative". `default` REQUIRED means the key has
    none.
    """

    kind: str
    doc: str
    length: int = 0
    domain: str = "any"
    choices: tuple[str, ...] = ()
    default: Any = REQUIRED

    @property
    def required(self) -> bool:
        return self.default is REQUIRED


def _kind(annotation: Any, k: _Key, where: str) -> str:
    if annotation is float:
        return "real"
    if annotation is bool:
        return "boolean"
    if annotation is str:
        return "identifier" if k.choices is None else "choice"
    if get_origin(annotation) is tuple and get_args(annotation) == (float, ...):
        assert k.length > 0, f"{where}: a list key needs its length"
        return "reals"
    if get_origin(annotation) is tuple and get_args(annotation) == (tuple[float, ...], ...):
        assert k.length > 0, f"{where}: a rows key needs the length of a row"
        return "rows"
    raise AssertionError(
        f"{where}: a key is a float, a tuple of floats or of tuples of floats, a bool or a str"
    )


_ATTRIBUTES: dict[type, dict[str, str]] = {}
_SCHEMAS: dict[type, dict[str, Field]] = {}


def _attributes(cls: type) -> dict[str, str]:
    """The section's keys in the file, each with its dataclass field's name."""
    if cls not in _ATTRIBUTES:
        _ATTRIBUTES[cls] = {
            (f.metadata[_KEY].name or f.name): f.name
            for f in dataclasses.fields(cls)
            if _KEY in f.metadata
        }
    return _ATTRIBUTES[cls]


def schema(cls: type) -> dict[str, Field]:
    """The keys of a section, in declaration order, derived from its dataclass (the parser's
    schema: a field added to the dataclass is a key of the file, with its default)."""
    if cls not in _SCHEMAS:
        _SCHEMAS[cls] = _derive(cls)
    return _SCHEMAS[cls]


def _derive(cls: type) -> dict[str, Field]:
    hints = get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        k = f.metadata.get(_KEY)
        if k is None:  # not a key of the file (a sub-section of `Config`, its source)
            continue
        kind = _kind(hints[f.name], k, f"{cls.__name__}.{f.name}")
        default = REQUIRED if f.default is MISSING else f.default
        out[k.name or f.name] = Field(kind, k.doc, k.length, k.domain, k.choices or (), default)
    return out


def _describe(f: Field) -> str:
    what = {"positive": "positive ", "nonnegative": "non-negative ", "any": ""}[f.domain]
    if f.kind == "real":
        return f"a finite {what}number"
    if f.kind == "reals":
        return f"a list of {f.length} finite {what}numbers"
    if f.kind == "rows":
        return f"a list of rows of {f.length} finite {what}numbers each"
    if f.kind == "choice":
        return "one of " + ", ".join(f'"{c}"' for c in f.choices)
    if f.kind == "boolean":
        return "true or false"
    return "a C identifier"


def _element(f: Field) -> Field:
    """The field of one item of a list field."""
    return Field("real", f.doc, domain=f.domain)


def _number(value: Any, f: Field) -> float | None:
    """The value as a float if it is an acceptable number for `f`, else None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        x = float(value)
    except OverflowError:  # an integer beyond any double
        return None
    if not math.isfinite(x):
        return None
    if f.domain == "positive" and not x > 0:
        return None
    if f.domain == "nonnegative" and not x >= 0:
        return None
    return x


def _shown(value: Any, limit: int = 60) -> str:
    """A value as the message quotes it: its repr, cut short (a 5000-digit integer, a deeply
    nested list)."""
    try:
        text = repr(value)
    except RecursionError:
        text = "a deeply nested value"
    return text if len(text) <= limit else text[:limit] + "..."


def _check_value(value: Any, f: Field, where: str) -> Any:
    bad = UserError(f"{where}: expected {_describe(f)}, got {_shown(value)}")
    if f.kind == "real":
        x = _number(value, f)
        if x is None:
            raise bad
        return x
    if f.kind == "reals":
        if not isinstance(value, list) or len(value) != f.length:
            raise bad
        out = []
        for i, item in enumerate(value):
            x = _number(item, f)
            if x is None:
                raise UserError(
                    f"{where}[{i}]: expected {_describe(_element(f))}, got {_shown(item)}"
                )
            out.append(x)
        return tuple(out)
    if f.kind == "rows":
        if not isinstance(value, list):
            raise bad
        row = replace(f, kind="reals")
        return tuple(_check_value(item, row, f"{where}[{i}]") for i, item in enumerate(value))
    if f.kind == "choice":
        if value not in f.choices:
            raise bad
        return value
    if f.kind == "boolean":
        if not isinstance(value, bool):
            raise bad
        return value
    if f.kind == "identifier":
        if not isinstance(value, str) or not _IDENTIFIER.match(value):
            raise bad
        why = cnames.refusal(value)
        if why:
            raise UserError(f"{where}: {why}; choose another name")
        if len(value) > MAX_NAME_LENGTH:
            raise UserError(
                f"{where}: {value!r} is longer than {MAX_NAME_LENGTH} characters; C99 "
                f"guarantees 31 significant characters to {value}_initialize"
            )
        return value
    raise AssertionError(f"unknown field kind {f.kind}")


def _unknown_key(key: str, known: list[str], where: str) -> UserError:
    same_letters = [k for k in known if k.lower() == str(key).lower()]
    hint = same_letters or difflib.get_close_matches(key, known, n=1)
    more = "".join(f" (did you mean '{k}'?)" for k in hint)
    return UserError(f"{where}: unknown key '{key}'{more}; known keys: {', '.join(known)}")


_T = TypeVar("_T", bound=Section)


def parse_section(
    raw: Any,
    cls: type[_T],
    prefix: str,
    source: str,
    choices: Mapping[str, tuple[str, ...]] | None = None,
) -> _T:
    """Validate one table against the section `cls` (each value, then the section's paired
    checks); fill defaults. `choices` gives the values of a key known only at run time (`law`)."""
    keys = schema(cls)
    if choices:
        keys = {k: replace(f, choices=choices.get(k, f.choices)) for k, f in keys.items()}
    where = f"{source}: {prefix.rstrip('.') or 'top level'}"
    if not isinstance(raw, dict):
        raise UserError(f"{where}: expected a table, got {_shown(raw)}")
    for name in raw:
        if name not in keys:
            raise _unknown_key(name, list(keys), f"{source}: {prefix}{name}")
    values: dict[str, Any] = {}
    for name, f in keys.items():
        if name in raw:
            value = _check_value(raw[name], f, f"{source}: {prefix}{name}")
        elif f.required:
            raise UserError(f"{source}: {prefix}{name}: missing; expected {_describe(f)} ({f.doc})")
        else:
            continue  # the dataclass's default
        values[_attributes(cls)[name]] = value
    return cls(**values).validate(source, prefix)


# --- the common part of every configuration ----------------------------------------------------


@section
class TopLevel(Section):
    """The keys outside any table."""

    name: str = key("C identifier prefix of the generated files and symbols")
    law: str = key("the control law", choices=())  # choices: the registered laws, given by `parse`
    precision: str = key(
        "floating-point type of the generated code", choices=PRECISIONS, default="double"
    )
    sample_time: float = key("s, the fixed step of the emitted code", domain="positive")
    strict: bool = key(
        "refuse (true) or only warn about (false) a design that the "
        "design checks find unstable at the sample time",
        default=True,
    )

    def validate(self, source: str, prefix: str) -> Self:
        if not self.sample_time >= MIN_SAMPLE_TIME:
            # Every flight (the design check's included) takes duration / sample_time steps.
            raise UserError(
                f"{source}: {prefix}sample_time: {self.sample_time:g} s is below "
                f"{MIN_SAMPLE_TIME:g} s (a 100 kHz loop); no quadrotor needs a faster one"
            )
        if not self.sample_time <= MAX_SAMPLE_TIME:
            raise UserError(
                f"{source}: {prefix}sample_time: {self.sample_time:g} s is above "
                f"{MAX_SAMPLE_TIME:g} s (a 10 Hz loop); no quadrotor's attitude holds with a "
                f"slower one"
            )
        return self


# Positional construction (`Vehicle(*symbols)`, in this field order) serves the symbolic plants.
@section(kw_only=False)
class Vehicle(Section):
    """Physical parameters of the quadrotor (Table 1), used by the plant models."""

    m: float = key("kg, mass (Table 1)", domain="positive")
    g: float = key("m/s^2, gravity (Table 1)", domain="positive")
    L: float = key("m, arm length (Table 1)", domain="positive")
    Jx: float = key("kg m^2, roll inertia (Table 1)", domain="positive")
    Jy: float = key("kg m^2, pitch inertia (Table 1)", domain="positive")
    Jz: float = key("kg m^2, yaw inertia (Table 1)", domain="positive")
    kx: float = key("N/(m/s), drag along x (Table 1)", domain="nonnegative")
    ky: float = key("N/(m/s), drag along y (Table 1)", domain="nonnegative")
    kz: float = key("N/(m/s), drag along z (Table 1)", domain="nonnegative")
    f: float = key("m, force-to-moment factor of the yaw moment f*U4 (Table 1)", domain="positive")
    # Not in Table 1: only the rigid-body plant (eqs. 12, 13) uses them.
    Jr: float = key(
        "kg m^2, rotor inertia of eq. (12); not given by the paper",
        domain="nonnegative",
        default=6.0e-5,
    )
    kf: float = key(
        "N/(rad/s)^2, rotor thrust coefficient F = kf*Omega^2; not given by the paper",
        domain="positive",
        default=3.13e-5,
    )
    # The rotors' range, not in the paper: absent (inf) means no saturation anywhere.
    thrust_max: float = key(
        "N, the most thrust one rotor delivers; gives the default "
        "command limits and saturates the plants' rotors",
        domain="positive",
        default=math.inf,
    )
    thrust_min: float = key(
        "N, the least thrust one rotor delivers (with thrust_max)",
        domain="nonnegative",
        default=0.0,
    )

    def validate(self, source: str, prefix: str) -> Self:
        if not self.thrust_min < self.thrust_max:
            raise UserError(
                f"{source}: {prefix}thrust_max: {self.thrust_max:g} is not above "
                f"thrust_min = {self.thrust_min:g}"
            )
        return self

    @property
    def has_rotor_range(self) -> bool:
        return self.thrust_max != math.inf

    def rotor_limits(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(u_min, u_max) of U1..U4 that four rotors in [thrust_min, thrust_max] can deliver:
        U1 = F1+F2+F3+F4 in [4 Fmin, 4 Fmax]; U2, U3, U4, each two rotors minus two others
        (eq. 5), in +-2 (Fmax - Fmin)."""
        span = 2 * (self.thrust_max - self.thrust_min)
        return ((4 * self.thrust_min, -span, -span, -span), (4 * self.thrust_max, span, span, span))


@section
class Guards(Section):
    """What the generated step checks beyond the paper's law (all off: exactly the law)."""

    nonfinite: bool = key(
        "a non-finite input or result leaves the state untouched and holds the last valid command",
        default=True,
    )
    cos_floor: float = key(
        "floor of |cos(phi) cos(theta)| in the thrust's tilt "
        "compensation (Assumption 2), below 1; 0 turns it off",
        domain="nonnegative",
        default=0.1,
    )
    u_min: tuple[float, ...] = key(
        "lower limits of U1..U4; absent: no limits", length=4, default=()
    )
    u_max: tuple[float, ...] = key(
        "upper limits of U1..U4; absent: no limits", length=4, default=()
    )

    def validate(self, source: str, prefix: str) -> Self:
        if bool(self.u_min) != bool(self.u_max):
            missing = "u_max" if self.u_min else "u_min"
            raise UserError(f"{source}: {prefix}{missing}: missing; u_min and u_max come together")
        for i, (lo, hi) in enumerate(self.limits):
            if not lo < hi:
                raise UserError(
                    f"{source}: {prefix}u_max[{i}]: {hi:g} is not above u_min[{i}] = {lo:g}"
                )
        if not self.cos_floor < 1:
            # |cos(phi) cos(theta)| <= 1: a floor of 1 or more acts at every step, even level.
            raise UserError(
                f"{source}: {prefix}cos_floor: expected 0 (off) or a number in (0, 1), "
                f"got {self.cos_floor:g}"
            )
        return self

    @property
    def limits(self) -> tuple[tuple[float, float], ...]:
        return tuple(zip(self.u_min, self.u_max))


# The waypoints a scenario may list: the batch loop in C scans them at every step.
MAX_WAYPOINTS = 256


@section
class ScenarioSection(Section):
    """One of the configuration's own scenarios (`[scenario]`, or several as `[[scenario]]`,
    optional): per channel z, phi, theta, psi the reference x_d(t) = step + ramp t + amplitude
    sin(frequency t) + the waypoints' quintic blend (`reference.py`); per disturbance channel
    x, y, z, phi, theta, psi the acceleration d(t) = disturbance sin(disturbance_frequency t)."""

    name: str = key("the scenario's name (`--scenario NAME`)", default="custom")
    duration: float = key("s, the flight's length", domain="positive", default=20.0)
    step: tuple[float, ...] = key(
        "constant part of the reference of z (m), phi, theta, psi (rad)",
        length=4,
        default=(0.0,) * 4,
    )
    ramp: tuple[float, ...] = key(
        "slope of the reference, m/s and rad/s (0: none)", length=4, default=(0.0,) * 4
    )
    amplitude: tuple[float, ...] = key(
        "amplitude of a sinusoid in the reference, m and rad",
        length=4,
        domain="nonnegative",
        default=(0.0,) * 4,
    )
    frequency: tuple[float, ...] = key(
        "rad/s, its angular frequency", length=4, domain="nonnegative", default=(0.0,) * 4
    )
    waypoints: tuple[tuple[float, ...], ...] = key(
        "rows [t (s), z (m), phi, theta, psi (rad)], t increasing: the reference passes through "
        "them with a quintic rest-to-rest blend between consecutive rows, added to the other "
        "terms (none: no waypoints)",
        length=5,
        default=(),
    )
    disturbance: tuple[float, ...] = key(
        "amplitudes of the disturbance accelerations of x, y, z (m/s^2), phi, theta, psi (rad/s^2)",
        length=6,
        domain="nonnegative",
        default=(0.0,) * 6,
    )
    disturbance_frequency: tuple[float, ...] = key(
        "rad/s, their angular frequencies",
        length=6,
        domain="nonnegative",
        default=(1.0,) * 6,
    )
    window: tuple[float, ...] = key(
        "s, [start, end] of the time the bounds apply (default: the second half)",
        length=2,
        domain="nonnegative",
        default=(),
    )
    bounds: tuple[float, ...] = key(
        "max |e| of z (m), phi, theta, psi (rad) over the window",
        length=4,
        domain="positive",
        default=(0.02, 0.01, 0.01, 0.01),
    )

    def validate(self, source: str, prefix: str) -> Self:
        if self.name == "paper":
            raise UserError(
                f"{source}: {prefix}name: 'paper' is the paper's scenario; give yours another name"
            )
        w = self.window or (self.duration / 2, self.duration)
        if not w[0] < w[1] <= self.duration:  # the start is non-negative: the key's domain
            raise UserError(
                f"{source}: {prefix}window: expected 0 <= start < end <= duration "
                f"= {self.duration:g}, got {list(w)}"
            )
        rows = self.waypoints
        if len(rows) > MAX_WAYPOINTS:
            raise UserError(
                f"{source}: {prefix}waypoints: {len(rows)} rows, at most {MAX_WAYPOINTS} are "
                f"accepted"
            )
        for j, row in enumerate(rows):
            where = f"{source}: {prefix}waypoints[{j}][0]"
            if not 0 <= row[0] <= self.duration:
                raise UserError(
                    f"{where}: t = {row[0]:g} s is outside the flight [0, {self.duration:g}] s"
                )
            if j and not row[0] > rows[j - 1][0]:
                raise UserError(
                    f"{where}: t = {row[0]:g} s is not after the previous waypoint's "
                    f"{rows[j - 1][0]:g} s; times must increase"
                )
        return replace(self, window=tuple(w))


# How closely vehicle.thrust_max must match the [motors] curve at pwm_max when both are given.
MOTORS_THRUST_RTOL = 1e-4


@section
class Motors(Section):
    """The motors of a vehicle with a firmware (optional): one thrust curve of one rotor,
    F = thrust_k2 pwm^2 + thrust_k1 pwm (N), read by the firmware build (as -D flags), the
    virtual drone and the vehicle's thrust limit alike."""

    pwm_max: float = key(
        "the highest PWM command the firmware sends (the board takes 0..511)", domain="positive"
    )
    thrust_k2: float = key(
        "N per PWM^2 of one rotor's thrust F = k2 pwm^2 + k1 pwm", domain="nonnegative"
    )
    thrust_k1: float = key(
        "N per PWM of one rotor's thrust F = k2 pwm^2 + k1 pwm",
        domain="nonnegative",
        default=0.0,
    )

    def validate(self, source: str, prefix: str) -> Self:
        if not (self.pwm_max.is_integer() and self.pwm_max <= 511):
            raise UserError(
                f"{source}: {prefix}pwm_max: expected a whole number up to 511 (a 9-bit "
                f"speed command), got {self.pwm_max:g}"
            )
        # the firmware computes the curve in float: a rotor that lifts nothing, or more than a
        # float holds, would fly nothing or infinity
        for name in ("thrust_k2", "thrust_k1"):
            value = getattr(self, name)
            if value and not FLT_MIN <= value <= FLT_MAX:
                raise UserError(
                    f"{source}: {prefix}{name}: {value:g} is outside the range of the "
                    f"firmware's float ({FLT_MIN:.7g} to {FLT_MAX:.7g}), or 0"
                )
        if not 0 < self.f_max <= FLT_MAX:
            raise UserError(
                f"{source}: {prefix}thrust_k2: the curve gives {self.f_max:g} N at pwm_max = "
                f"{self.pwm_max:g}; a rotor must lift something, and within a float's range"
            )
        return self

    def thrust(self, pwm: float) -> float:
        return self.thrust_k2 * pwm * pwm + self.thrust_k1 * pwm

    @property
    def f_max(self) -> float:
        """N, the thrust limit of one rotor: the curve at the PWM cap."""
        return self.thrust(self.pwm_max)


# The parameters of the selected law: the law's own section class (its registry entry names it).
P = TypeVar("P", bound=Section)


@section
class Config(TopLevel, Generic[P]):
    """A validated configuration: the top-level keys, the vehicle, and every law section
    present. `Config[asmc.Params]` is a configuration whose selected law is ASMC."""

    vehicle: Vehicle
    guards: Guards = Guards()
    law_sections: Mapping[str, Section] = dataclasses.field(default_factory=dict)
    source: str = "<defaults>"
    scenario: ScenarioSection | None = None  # the scenario flown by default, when there is one
    scenarios: tuple[ScenarioSection, ...] = ()  # all of [scenario] or [[scenario]], in order
    motors: Motors | None = None  # the optional [motors] table

    @property
    def params(self) -> P:
        """The section of the selected law, an instance of its params class."""
        return cast(P, self.law_sections[self.law])

    def normalized(self) -> dict[str, Any]:
        """Every resolved value (defaults filled in), independent of the file it came from."""
        top: dict[str, Any] = TopLevel.as_dict(self)
        top["vehicle"] = self.vehicle.as_dict()
        if not self.vehicle.has_rotor_range:  # absent keys keep the hash of older files
            del top["vehicle"]["thrust_max"], top["vehicle"]["thrust_min"]
        top["guards"] = self.guards.as_dict()
        if self.scenario is not None:  # absent: the hash of older files is unchanged
            own = [
                {k: v for k, v in sc.as_dict().items() if k != "waypoints" or v}
                for sc in (self.scenarios or (self.scenario,))
            ]
            top["scenario"] = own[0] if len(own) == 1 else own
        if self.motors is not None:
            top["motors"] = self.motors.as_dict()
        for law, params in sorted(self.law_sections.items()):
            top[law] = params.as_dict()
        return top

    def sha256(self) -> str:
        # json writes a tuple as a list: the hash is that of the file's values
        text = json.dumps(self.normalized(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def parse(raw: Mapping[str, Any], source: str, law_params: Mapping[str, type[Section]]) -> Config:
    """Validate a configuration table. `law_params` maps each known law to its params class."""
    top_schema = schema(TopLevel)
    sections = ("vehicle", "guards", "scenario", "motors", *law_params)
    flat = {k: v for k, v in raw.items() if k not in sections}
    if "tuning" in flat:  # an input of `asmcgen tune`, whose output is what flies
        raise UserError(
            f"{source}: [tuning]: read only by `asmcgen tune`; run `asmcgen tune {source} "
            f"-o OUT` and use OUT"
        )
    for name in flat:
        if name not in top_schema:
            raise _unknown_key(name, list(top_schema) + list(sections), f"{source}: {name}")
    if "law" not in flat and not set(law_params) & set(raw):
        raise UserError(
            f"{source}: law: missing, and no law section ([{'], ['.join(law_params)}]); "
            f"`asmcgen tune {source} -o OUT` writes the [asmc] gains from [vehicle]"
        )
    top = parse_section(flat, TopLevel, "", source, choices={"law": tuple(law_params)})
    if "vehicle" not in raw:
        raise UserError(f"{source}: [vehicle]: missing section (Table 1 parameters)")
    vehicle = parse_section(raw["vehicle"], Vehicle, "vehicle.", source)
    if "thrust_min" in raw["vehicle"] and "thrust_max" not in raw["vehicle"]:
        raise UserError(f"{source}: vehicle.thrust_max: missing; thrust_min needs thrust_max")
    guards_raw = raw.get("guards", {})
    limits_given = not isinstance(guards_raw, dict) or {"u_min", "u_max"} & set(guards_raw)
    if vehicle.has_rotor_range and not limits_given:
        # the default command limits: what the rotors can deliver
        lo, hi = vehicle.rotor_limits()
        guards_raw = {**guards_raw, "u_min": list(lo), "u_max": list(hi)}
    guards = parse_section(guards_raw, Guards, "guards.", source)
    law_sections = {
        law: parse_section(raw[law], cls, f"{law}.", source)
        for law, cls in law_params.items()
        if law in raw
    }
    if top.precision == "float":
        _check_float_range(
            source,
            {
                "": top,
                "vehicle.": vehicle,
                "guards.": guards,
                **{f"{law}.": sec for law, sec in law_sections.items()},
            },
        )
    scenarios = parse_scenarios(raw["scenario"], source) if "scenario" in raw else ()
    for sc, prefix in zip(scenarios, _scenario_prefixes(raw.get("scenario"))):
        _check_scenario_steps(sc, top.sample_time, source, prefix)
    motors = parse_section(raw["motors"], Motors, "motors.", source) if "motors" in raw else None
    if motors is not None and vehicle.has_rotor_range:
        # One thrust range: the firmware's mixer clamps each rotor to the curve's top (at
        # pwm_max), the plants and the command limits to thrust_max; they must be the same.
        top_thrust = motors.f_max
        if not math.isclose(vehicle.thrust_max, top_thrust, rel_tol=MOTORS_THRUST_RTOL):
            raise UserError(
                f"{source}: vehicle.thrust_max: {vehicle.thrust_max:g} N is not the [motors] "
                f"curve's {top_thrust:.6g} N at pwm_max = {motors.pwm_max:g} (thrust_k2 pwm^2 + "
                f"thrust_k1 pwm); make them agree or leave thrust_max out"
            )
    cfg: Config = Config(
        **{a: getattr(top, a) for a in _attributes(TopLevel).values()},
        vehicle=vehicle,
        guards=guards,
        law_sections=law_sections,
        source=source,
        scenario=scenarios[0] if scenarios else None,
        scenarios=scenarios,
        motors=motors,
    )
    return with_law(cfg, top.law, law_params[top.law])


def _check_scenario_steps(sc: ScenarioSection, step: float, source: str, prefix: str) -> None:
    """A flight of at least one step, at most MAX_SCENARIO_STEPS, judged over at least one."""
    if not step <= sc.duration <= MAX_SCENARIO_STEPS * step:
        raise UserError(
            f"{source}: {prefix}duration: {sc.duration:g} s is {sc.duration / step:.3g} steps of "
            f"sample_time = {step:g} s; expected 1 to {MAX_SCENARIO_STEPS:g} steps"
        )
    start, end = sc.window
    if not end - start >= step:
        raise UserError(
            f"{source}: {prefix}window: [{start:g}, {end:g}] s holds no whole step of "
            f"sample_time = {step:g} s, so nothing would be judged"
        )


def parse_scenario(raw: Any, source: str, prefix: str = "scenario.") -> ScenarioSection:
    """One validated scenario table: defaults filled in, the window resolved, the waypoints'
    times checked."""
    return parse_section(raw, ScenarioSection, prefix, source)


def _scenario_prefixes(raw: Any) -> list[str]:
    """How messages name each scenario's keys: `scenario.` for one table, `scenario[i].` for
    each of an array of tables."""
    return [f"scenario[{i}]." for i in range(len(raw))] if isinstance(raw, list) else ["scenario."]


def parse_scenarios(raw: Any, source: str) -> tuple[ScenarioSection, ...]:
    """`[scenario]` (one table) or `[[scenario]]` (several, each named; the first is flown by
    default): validated, names distinct."""
    if isinstance(raw, list):
        if not raw:
            raise UserError(f"{source}: scenario: expected a table or tables, got an empty list")
        out = tuple(
            parse_scenario(item, source, prefix)
            for item, prefix in zip(raw, _scenario_prefixes(raw))
        )
        seen: dict[str, int] = {}
        for i, sc in enumerate(out):
            if sc.name in seen:
                raise UserError(
                    f"{source}: scenario[{i}].name: {sc.name!r} is also the name of "
                    f"scenario[{seen[sc.name]}]; `--scenario NAME` needs distinct names"
                )
            seen[sc.name] = i
        return out
    return (parse_scenario(raw, source),)


def _check_float_range(source: str, sections: Mapping[str, Section]) -> None:
    """With precision = "float", every number is a float literal of the generated C: it must be
    0 or a normal float, neither overflowing to infinity nor flushing to zero or a subnormal."""
    for prefix, sec in sections.items():
        for name, value in sec.as_dict().items():
            items = (
                [(f"{prefix}{name}[{i}]", v) for i, v in enumerate(value)]
                if isinstance(value, tuple)
                else [(f"{prefix}{name}", value)]
            )
            for where, v in items:
                # Configured numbers are finite; an infinite default (thrust_max) means "not
                # given" and is never a C literal.
                if (
                    isinstance(v, bool)
                    or not isinstance(v, float)
                    or v == 0
                    or not math.isfinite(v)
                ):
                    continue
                if abs(v) > FLT_MAX:
                    raise UserError(
                        f"{source}: {where}: {v:g} overflows a float (largest "
                        f'{FLT_MAX:.7g}); precision = "float" needs smaller values'
                    )
                if abs(v) < FLT_MIN:
                    raise UserError(
                        f"{source}: {where}: {v:g} is below the smallest normal "
                        f"float ({FLT_MIN:.7g}) and would lose its precision or "
                        f'flush to 0 with precision = "float"'
                    )


def with_law(cfg: Config, law: str, params: type[Section]) -> Config:
    """`cfg` with another law selected (same vehicle and step). A law whose section is absent
    takes its defaults, if every key has one."""
    sections = dict(cfg.law_sections)
    if law not in sections:
        if any(f.required for f in schema(params).values()):
            raise UserError(
                f'{cfg.source}: [{law}]: missing section (the parameters of law = "{law}")'
            )
        sections[law] = parse_section({}, params, f"{law}.", cfg.source)
    return replace(cfg, law=law, law_sections=sections)


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning every way it can fail into a `UserError` naming the file."""
    p = Path(path)
    try:
        info = os.stat(p)  # before opening: opening a FIFO would wait for a writer
    except FileNotFoundError:
        raise UserError(f"{p}: no such configuration file") from None
    except OSError as exc:
        raise UserError(f"{p}: cannot read: {exc.strerror}") from None
    if stat.S_ISDIR(info.st_mode):
        raise UserError(f"{p}: is a directory, not a configuration file")
    if not stat.S_ISREG(info.st_mode):
        raise UserError(
            f"{p}: not a regular file (a device, FIFO or socket); a configuration is a TOML file"
        )
    if info.st_size > MAX_CONFIG_BYTES:
        raise UserError(
            f"{p}: {info.st_size} bytes; a configuration is at most {MAX_CONFIG_BYTES} bytes"
        )
    try:
        # O_NONBLOCK: if the path was swapped for a FIFO since the stat, do not wait on it.
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK)
        with os.fdopen(fd, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                raise UserError(f"{p}: not a regular file; a configuration is a TOML file")
            data = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise UserError(f"{p}: cannot read: {exc.strerror}") from None
    if len(data) > MAX_CONFIG_BYTES:
        raise UserError(f"{p}: more than {MAX_CONFIG_BYTES} bytes; a configuration is smaller")
    try:
        return tomllib.loads(data.decode("utf-8-sig"))
    except UnicodeDecodeError:
        raise UserError(f"{p}: not a text (UTF-8) file") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{p}: not valid TOML: {exc}") from None
    except RecursionError:
        raise UserError(f"{p}: not a configuration: arrays or tables nested too deep") from None
    except ValueError as exc:  # an integer of more digits than Python converts
        raise UserError(f"{p}: not a configuration: {exc}") from None


def shipped_config_path(name: str = "asmc") -> Path:
    """The path of a configuration shipped inside the package (`asmcgen/configs/NAME.toml`)."""
    return Path(str(resources.files("asmcgen") / "configs" / f"{name}.toml"))

"""Configuration: TOML loading, a small declarative schema, validation, and the shipped defaults.

This room knows nothing of control laws or code generation. A law brings its own section schema
(built with `Field`) and `parse` validates it next to the common keys, so a configuration is either
entirely valid or refused with one message naming the file and the key.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import os
import re
import stat
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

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
FLT_MIN = 1.1754943508222875e-38
FLT_MAX = 3.4028234663852886e38
# The shortest step accepted: every flight, the design check's included, takes duration / step
# steps.
MIN_SAMPLE_TIME = 1e-5


@dataclass(frozen=True)
class Field:
    """One key of a section: what it holds and which values are acceptable.

    kind: "real" (one number), "reals" (a list of `length` numbers), "rows" (a list of lists of
    `length` numbers each), "choice" (one of `choices`), "identifier" (a C identifier),
    "boolean". domain: "any", "positive" or "nonnegative".
    `default` None means the key is required.
    """

    kind: str
    doc: str
    length: int = 0
    domain: str = "any"
    choices: tuple[str, ...] = ()
    default: Any = None


Schema = Mapping[str, Field]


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
    more = f" (did you mean '{hint[0]}'?)" if hint else ""
    return UserError(f"{where}: unknown key '{key}'{more}; known keys: {', '.join(known)}")


def _plain(value: Any) -> Any:
    """Tuples (of tuples) as lists, for JSON."""
    return [_plain(v) for v in value] if isinstance(value, tuple) else value


def parse_section(raw: Any, schema: Schema, prefix: str, source: str) -> dict[str, Any]:
    """Validate one table against its schema; fill defaults; return plain values."""
    where = f"{source}: {prefix.rstrip('.') or 'top level'}"
    if not isinstance(raw, dict):
        raise UserError(f"{where}: expected a table, got {_shown(raw)}")
    for key in raw:
        if key not in schema:
            raise _unknown_key(key, list(schema), f"{source}: {prefix}{key}")
    out: dict[str, Any] = {}
    for key, f in schema.items():
        if key in raw:
            out[key] = _check_value(raw[key], f, f"{source}: {prefix}{key}")
        elif f.default is None:
            raise UserError(f"{source}: {prefix}{key}: missing; expected {_describe(f)} ({f.doc})")
        else:
            out[key] = f.default
    return out


# --- the common part of every configuration ----------------------------------------------------

TOP_SCHEMA: dict[str, Field] = {
    "name": Field("identifier", "C identifier prefix of the generated files and symbols"),
    "law": Field("choice", "the control law", choices=()),  # choices filled by `parse`
    "precision": Field(
        "choice", "floating-point type of the generated code", choices=PRECISIONS, default="double"
    ),
    "sample_time": Field("real", "s, the fixed step of the emitted code", domain="positive"),
    "strict": Field(
        "boolean",
        "refuse (true) or only warn about (false) a design that the "
        "design checks find unstable at the sample time",
        default=True,
    ),
}

VEHICLE_SCHEMA: dict[str, Field] = {
    "m": Field("real", "kg, mass (Table 1)", domain="positive"),
    "g": Field("real", "m/s^2, gravity (Table 1)", domain="positive"),
    "L": Field("real", "m, arm length (Table 1)", domain="positive"),
    "Jx": Field("real", "kg m^2, roll inertia (Table 1)", domain="positive"),
    "Jy": Field("real", "kg m^2, pitch inertia (Table 1)", domain="positive"),
    "Jz": Field("real", "kg m^2, yaw inertia (Table 1)", domain="positive"),
    "kx": Field("real", "N/(m/s), drag along x (Table 1)", domain="nonnegative"),
    "ky": Field("real", "N/(m/s), drag along y (Table 1)", domain="nonnegative"),
    "kz": Field("real", "N/(m/s), drag along z (Table 1)", domain="nonnegative"),
    "f": Field(
        "real", "m, force-to-moment factor of the yaw moment f*U4 (Table 1)", domain="positive"
    ),
    # Not in Table 1: only the rigid-body plant (eqs. 12, 13) uses them.
    "Jr": Field(
        "real",
        "kg m^2, rotor inertia of eq. (12); not given by the paper",
        domain="nonnegative",
        default=6.0e-5,
    ),
    "kf": Field(
        "real",
        "N/(rad/s)^2, rotor thrust coefficient F = kf*Omega^2; not given by the paper",
        domain="positive",
        default=3.13e-5,
    ),
    # The rotors' range, not in the paper: absent means no saturation anywhere.
    "thrust_max": Field(
        "real",
        "N, the most thrust one rotor delivers; gives the default "
        "command limits and saturates the plants' rotors",
        domain="positive",
        default=math.inf,
    ),
    "thrust_min": Field(
        "real",
        "N, the least thrust one rotor delivers (with thrust_max)",
        domain="nonnegative",
        default=0.0,
    ),
}


GUARDS_SCHEMA: dict[str, Field] = {
    "nonfinite": Field(
        "boolean",
        "a non-finite input or result leaves the state untouched and holds the last valid command",
        default=True,
    ),
    "cos_floor": Field(
        "real",
        "floor of |cos(phi) cos(theta)| in the thrust's tilt "
        "compensation (Assumption 2), below 1; 0 turns it off",
        domain="nonnegative",
        default=0.1,
    ),
    "u_min": Field("reals", "lower limits of U1..U4; absent: no limits", length=4, default=()),
    "u_max": Field("reals", "upper limits of U1..U4; absent: no limits", length=4, default=()),
}


# The configuration's own scenarios (`[scenario]`, or several as `[[scenario]]`, optional): per
# channel z, phi, theta, psi the reference x_d(t) = step + ramp t + amplitude sin(frequency t) +
# the waypoints' quintic blend (`reference.py`); per disturbance channel x, y, z, phi, theta, psi
# the acceleration d(t) = disturbance sin(disturbance_frequency t).
# The waypoints a scenario may list: the batch loop in C scans them at every step.
MAX_WAYPOINTS = 256
SCENARIO_SCHEMA: dict[str, Field] = {
    "name": Field("identifier", "the scenario's name (`--scenario NAME`)", default="custom"),
    "duration": Field("real", "s, the flight's length", domain="positive", default=20.0),
    "step": Field(
        "reals",
        "constant part of the reference of z (m), phi, theta, psi (rad)",
        length=4,
        default=(0.0,) * 4,
    ),
    "ramp": Field(
        "reals", "slope of the reference, m/s and rad/s (0: none)", length=4, default=(0.0,) * 4
    ),
    "amplitude": Field(
        "reals",
        "amplitude of a sinusoid in the reference, m and rad",
        length=4,
        domain="nonnegative",
        default=(0.0,) * 4,
    ),
    "frequency": Field(
        "reals", "rad/s, its angular frequency", length=4, domain="nonnegative", default=(0.0,) * 4
    ),
    "waypoints": Field(
        "rows",
        "rows [t (s), z (m), phi, theta, psi (rad)], t increasing: the reference passes through "
        "them with a quintic rest-to-rest blend between consecutive rows, added to the other "
        "terms (none: no waypoints)",
        length=5,
        default=(),
    ),
    "disturbance": Field(
        "reals",
        "amplitudes of the disturbance accelerations of x, y, z (m/s^2), phi, theta, psi (rad/s^2)",
        length=6,
        domain="nonnegative",
        default=(0.0,) * 6,
    ),
    "disturbance_frequency": Field(
        "reals",
        "rad/s, their angular frequencies",
        length=6,
        domain="nonnegative",
        default=(1.0,) * 6,
    ),
    "window": Field(
        "reals",
        "s, [start, end] of the time the bounds apply (default: the second half)",
        length=2,
        domain="nonnegative",
        default=(),
    ),
    "bounds": Field(
        "reals",
        "max |e| of z (m), phi, theta, psi (rad) over the window",
        length=4,
        domain="positive",
        default=(0.02, 0.01, 0.01, 0.01),
    ),
}


# The motors of a vehicle with a firmware (optional): one thrust curve, read by the firmware
# build (as -D flags), the virtual drone and the vehicle's thrust limit alike.
MOTORS_SCHEMA: dict[str, Field] = {
    "pwm_max": Field(
        "real",
        "the highest PWM command the firmware sends (the board takes 0..511)",
        domain="positive",
    ),
    "thrust_k2": Field(
        "real", "N per PWM^2 of one rotor's thrust F = k2 pwm^2 + k1 pwm", domain="nonnegative"
    ),
    "thrust_k1": Field(
        "real",
        "N per PWM of one rotor's thrust F = k2 pwm^2 + k1 pwm",
        domain="nonnegative",
        default=0.0,
    ),
}


# How closely vehicle.thrust_max must match the [motors] curve at pwm_max when both are given.
MOTORS_THRUST_RTOL = 1e-4


@dataclass(frozen=True)
class Motors:
    """PWM cap and thrust curve of one rotor, F = thrust_k2 pwm^2 + thrust_k1 pwm (N)."""

    pwm_max: float
    thrust_k2: float
    thrust_k1: float = 0.0

    def thrust(self, pwm: float) -> float:
        return self.thrust_k2 * pwm * pwm + self.thrust_k1 * pwm

    @property
    def f_max(self) -> float:
        """N, the thrust limit of one rotor: the curve at the PWM cap."""
        return self.thrust(self.pwm_max)


@dataclass(frozen=True)
class Guards:
    """What the generated step checks beyond the paper's law (all off: exactly the law)."""

    nonfinite: bool = True
    cos_floor: float = 0.1
    u_min: tuple[float, ...] = ()
    u_max: tuple[float, ...] = ()

    @property
    def limits(self) -> tuple[tuple[float, float], ...]:
        return tuple(zip(self.u_min, self.u_max))


@dataclass(frozen=True)
class Vehicle:
    """Physical parameters of the quadrotor (Table 1), used by the plant models."""

    m: float
    g: float
    L: float
    Jx: float
    Jy: float
    Jz: float
    kx: float
    ky: float
    kz: float
    f: float
    Jr: float
    kf: float
    thrust_max: float = math.inf  # N per rotor; inf: no rotor range given
    thrust_min: float = 0.0

    @property
    def has_rotor_range(self) -> bool:
        return self.thrust_max != math.inf

    def rotor_limits(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(u_min, u_max) of U1..U4 that four rotors in [thrust_min, thrust_max] can deliver:
        U1 = F1+F2+F3+F4 in [4 Fmin, 4 Fmax]; U2, U3, U4, each two rotors minus two others
        (eq. 5), in +-2 (Fmax - Fmin)."""
        span = 2 * (self.thrust_max - self.thrust_min)
        return ((4 * self.thrust_min, -span, -span, -span), (4 * self.thrust_max, span, span, span))


@dataclass(frozen=True)
class Config:
    """A validated configuration: the common keys, the vehicle, and every law section present."""

    name: str
    law: str
    precision: str
    sample_time: float
    vehicle: Vehicle
    strict: bool = True
    guards: Guards = Guards()
    law_sections: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    source: str = "<defaults>"
    scenario: Mapping[str, Any] | None = (
        None  # the scenario flown by default, when the file has one
    )
    scenarios: tuple[Mapping[str, Any], ...] = ()  # all of [scenario] or [[scenario]], in order
    motors: Motors | None = None  # the optional [motors] table

    @property
    def params(self) -> Mapping[str, Any]:
        """The section of the selected law."""
        return self.law_sections[self.law]

    def normalized(self) -> dict[str, Any]:
        """Every resolved value (defaults filled in), independent of the file it came from."""
        top = {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if f.name
            not in (
                "vehicle",
                "guards",
                "law_sections",
                "source",
                "scenario",
                "scenarios",
                "motors",
            )
        }
        top["vehicle"] = {f.name: getattr(self.vehicle, f.name) for f in fields(self.vehicle)}
        if not self.vehicle.has_rotor_range:  # absent keys keep the hash of older files
            del top["vehicle"]["thrust_max"], top["vehicle"]["thrust_min"]
        top["guards"] = {
            f.name: list(v) if isinstance(v := getattr(self.guards, f.name), tuple) else v
            for f in fields(self.guards)
        }
        if self.scenario is not None:  # absent: the hash of older files is unchanged
            own = [
                {k: _plain(v) for k, v in sc.items() if k != "waypoints" or v}
                for sc in (self.scenarios or (self.scenario,))
            ]
            top["scenario"] = own[0] if len(own) == 1 else own
        if self.motors is not None:
            top["motors"] = {f.name: getattr(self.motors, f.name) for f in fields(self.motors)}
        for law, section in sorted(self.law_sections.items()):
            top[law] = {k: list(v) if isinstance(v, tuple) else v for k, v in section.items()}
        return top

    def sha256(self) -> str:
        text = json.dumps(self.normalized(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def parse_scenario(raw: Any, source: str, prefix: str = "scenario.") -> dict[str, Any]:
    """One validated scenario table: defaults filled in, the window resolved, the waypoints'
    times checked."""
    sc = parse_section(raw, SCENARIO_SCHEMA, prefix, source)
    if sc["name"] == "paper":
        raise UserError(
            f"{source}: {prefix}name: 'paper' is the paper's scenario; give yours another name"
        )
    w = sc["window"] or (sc["duration"] / 2, sc["duration"])
    if not 0 <= w[0] < w[1] <= sc["duration"]:
        raise UserError(
            f"{source}: {prefix}window: expected 0 <= start < end <= duration "
            f"= {sc['duration']:g}, got {list(w)}"
        )
    sc["window"] = tuple(w)
    rows = sc["waypoints"]
    if len(rows) > MAX_WAYPOINTS:
        raise UserError(
            f"{source}: {prefix}waypoints: {len(rows)} rows, at most {MAX_WAYPOINTS} are accepted"
        )
    for j, row in enumerate(rows):
        where = f"{source}: {prefix}waypoints[{j}][0]"
        if not 0 <= row[0] <= sc["duration"]:
            raise UserError(
                f"{where}: t = {row[0]:g} s is outside the flight [0, {sc['duration']:g}] s"
            )
        if j and not row[0] > rows[j - 1][0]:
            raise UserError(
                f"{where}: t = {row[0]:g} s is not after the previous waypoint's "
                f"{rows[j - 1][0]:g} s; times must increase"
            )
    return sc


def parse_scenarios(raw: Any, source: str) -> tuple[dict[str, Any], ...]:
    """`[scenario]` (one table) or `[[scenario]]` (several, each named; the first is flown by
    default): validated, names distinct."""
    if isinstance(raw, list):
        if not raw:
            raise UserError(f"{source}: scenario: expected a table or tables, got an empty list")
        out = tuple(parse_scenario(item, source, f"scenario[{i}].") for i, item in enumerate(raw))
        seen: dict[str, int] = {}
        for i, sc in enumerate(out):
            if sc["name"] in seen:
                raise UserError(
                    f"{source}: scenario[{i}].name: {sc['name']!r} is also the name of "
                    f"scenario[{seen[sc['name']]}]; `--scenario NAME` needs distinct names"
                )
            seen[sc["name"]] = i
        return out
    return (parse_scenario(raw, source),)


def parse(raw: Mapping[str, Any], source: str, law_schemas: Mapping[str, Schema]) -> Config:
    """Validate a configuration table. `law_schemas` maps each known law to its section schema."""
    top_schema = dict(TOP_SCHEMA)
    top_schema["law"] = Field("choice", "the control law", choices=tuple(law_schemas))
    sections = {
        "vehicle": VEHICLE_SCHEMA,
        "guards": GUARDS_SCHEMA,
        "scenario": SCENARIO_SCHEMA,
        "motors": MOTORS_SCHEMA,
        **law_schemas,
    }
    flat = {k: v for k, v in raw.items() if k not in sections}
    for key in flat:
        if key not in top_schema:
            raise _unknown_key(key, list(top_schema) + list(sections), f"{source}: {key}")
    top = parse_section(flat, top_schema, "", source)
    if "vehicle" not in raw:
        raise UserError(f"{source}: [vehicle]: missing section (Table 1 parameters)")
    vehicle = parse_section(raw["vehicle"], VEHICLE_SCHEMA, "vehicle.", source)
    if "thrust_min" in raw["vehicle"] and "thrust_max" not in raw["vehicle"]:
        raise UserError(f"{source}: vehicle.thrust_max: missing; thrust_min needs thrust_max")
    if not vehicle["thrust_min"] < vehicle["thrust_max"]:
        raise UserError(
            f"{source}: vehicle.thrust_max: {vehicle['thrust_max']:g} is not above "
            f"thrust_min = {vehicle['thrust_min']:g}"
        )
    guards = parse_section(raw.get("guards", {}), GUARDS_SCHEMA, "guards.", source)
    if vehicle["thrust_max"] != math.inf and not guards["u_min"] and not guards["u_max"]:
        # the default command limits: what the rotors can deliver
        guards["u_min"], guards["u_max"] = Vehicle(**vehicle).rotor_limits()
    if bool(guards["u_min"]) != bool(guards["u_max"]):
        missing = "u_max" if guards["u_min"] else "u_min"
        raise UserError(f"{source}: guards.{missing}: missing; u_min and u_max come together")
    for i, (lo, hi) in enumerate(zip(guards["u_min"], guards["u_max"])):
        if not lo < hi:
            raise UserError(f"{source}: guards.u_max[{i}]: {hi:g} is not above u_min[{i}] = {lo:g}")
    if not top["sample_time"] >= MIN_SAMPLE_TIME:
        # Every flight (the design check's included) takes duration / sample_time steps.
        raise UserError(
            f"{source}: sample_time: {top['sample_time']:g} s is below "
            f"{MIN_SAMPLE_TIME:g} s (a 100 kHz loop); no quadrotor needs a faster one"
        )
    if not guards["cos_floor"] < 1:
        # |cos(phi) cos(theta)| <= 1: a floor of 1 or more acts at every step, even level.
        raise UserError(
            f"{source}: guards.cos_floor: expected 0 (off) or a number in (0, 1), "
            f"got {guards['cos_floor']:g}"
        )
    law_sections = {
        law: parse_section(raw[law], schema, f"{law}.", source)
        for law, schema in law_schemas.items()
        if law in raw
    }
    if top["precision"] == "float":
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
    motors = (
        Motors(**parse_section(raw["motors"], MOTORS_SCHEMA, "motors.", source))
        if "motors" in raw
        else None
    )
    if motors is not None and not (motors.pwm_max.is_integer() and motors.pwm_max <= 511):
        raise UserError(
            f"{source}: motors.pwm_max: expected a whole number up to 511 (a 9-bit "
            f"speed command), got {motors.pwm_max:g}"
        )
    if motors is not None and vehicle["thrust_max"] != math.inf:
        # One thrust range: the firmware's mixer clamps each rotor to the curve's top (at
        # pwm_max), the plants and the command limits to thrust_max; they must be the same.
        top_thrust = motors.f_max
        if not math.isclose(vehicle["thrust_max"], top_thrust, rel_tol=MOTORS_THRUST_RTOL):
            raise UserError(
                f"{source}: vehicle.thrust_max: {vehicle['thrust_max']:g} N is not the [motors] "
                f"curve's {top_thrust:.6g} N at pwm_max = {motors.pwm_max:g} (thrust_k2 pwm^2 + "
                f"thrust_k1 pwm); make them agree or leave thrust_max out"
            )
    cfg = Config(
        vehicle=Vehicle(**vehicle),
        guards=Guards(**guards),
        law_sections=law_sections,
        source=source,
        scenario=scenarios[0] if scenarios else None,
        scenarios=scenarios,
        motors=motors,
        **top,
    )
    return with_law(cfg, top["law"], law_schemas[top["law"]])


def _check_float_range(source: str, sections: Mapping[str, Mapping[str, Any]]) -> None:
    """With precision = "float", every number is a float literal of the generated C: it must be
    0 or a normal float, neither overflowing to infinity nor flushing to zero or a subnormal."""
    for prefix, section in sections.items():
        for key, value in section.items():
            items = (
                [(f"{prefix}{key}[{i}]", v) for i, v in enumerate(value)]
                if isinstance(value, tuple)
                else [(f"{prefix}{key}", value)]
            )
            for where, v in items:
                # Configured numbers are finite; an infinite default means "not given".
                if (
                    isinstance(v, bool)
                    or not isinstance(v, float)
                    or v == 0
                    or not math.isfinite(v)
                ):
                    continue
                if where == "vehicle.thrust_max" and v == math.inf:
                    continue  # no rotor range given (the default): never a C literal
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


def with_law(cfg: Config, law: str, schema: Schema) -> Config:
    """`cfg` with another law selected (same vehicle and step). A law whose section is absent
    takes its defaults, if every key has one."""
    sections = dict(cfg.law_sections)
    if law not in sections:
        if any(f.default is None for f in schema.values()):
            raise UserError(
                f'{cfg.source}: [{law}]: missing section (the parameters of law = "{law}")'
            )
        sections[law] = parse_section({}, schema, f"{law}.", cfg.source)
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
        # utf-8-sig: a byte-order mark, which some editors write first, is not part of the TOML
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

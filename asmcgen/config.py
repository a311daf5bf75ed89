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
import re
import tomllib
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from .errors import UserError

PRECISIONS = ("double", "float")

# C99 keywords and the names of the standard headers the generated code includes; a `name` equal
# to one of them would not compile.
C_RESERVED = frozenset(
    """auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef union
    unsigned void volatile while _Bool _Complex _Imaginary math stdint""".split()
)
# C99 guarantees 31 significant characters in an external identifier: NAME_initialize must fit.
MAX_NAME_LENGTH = 31 - len("_initialize")
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


@dataclass(frozen=True)
class Field:
    """One key of a section: what it holds and which values are acceptable.

    kind: "real" (one number), "reals" (a list of `length` numbers), "choice" (one of `choices`),
    "identifier" (a C identifier), "boolean". domain: "any", "positive" or "nonnegative".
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
    x = float(value)
    if not math.isfinite(x):
        return None
    if f.domain == "positive" and not x > 0:
        return None
    if f.domain == "nonnegative" and not x >= 0:
        return None
    return x


def _check_value(value: Any, f: Field, where: str) -> Any:
    bad = UserError(f"{where}: expected {_describe(f)}, got {value!r}")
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
                raise UserError(f"{where}[{i}]: expected {_describe(_element(f))}, got {item!r}")
            out.append(x)
        return tuple(out)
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
        if value in C_RESERVED:
            raise UserError(f"{where}: {value!r} is a reserved word in C; choose another name")
        if len(value) > MAX_NAME_LENGTH:
            raise UserError(f"{where}: {value!r} is longer than {MAX_NAME_LENGTH} characters; C99 "
                            f"guarantees 31 significant characters to {value}_initialize")
        return value
    raise AssertionError(f"unknown field kind {f.kind}")


def _unknown_key(key: str, known: list[str], where: str) -> UserError:
    hint = difflib.get_close_matches(key, known, n=1)
    more = f" (did you mean '{hint[0]}'?)" if hint else ""
    return UserError(f"{where}: unknown key '{key}'{more}; known keys: {', '.join(known)}")


def parse_section(raw: Any, schema: Schema, prefix: str, source: str) -> dict[str, Any]:
    """Validate one table against its schema; fill defaults; return plain values."""
    where = f"{source}: {prefix.rstrip('.') or 'top level'}"
    if not isinstance(raw, dict):
        raise UserError(f"{where}: expected a table, got {raw!r}")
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
    "precision": Field("choice", "floating-point type of the generated code",
                       choices=PRECISIONS, default="double"),
    "sample_time": Field("real", "s, the fixed step of the emitted code", domain="positive"),
    "strict": Field("boolean", "refuse (true) or only warn about (false) a design that the "
                    "design checks find unstable at the sample time", default=True),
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
    "f": Field("real", "m, force-to-moment factor of the yaw moment f*U4 (Table 1)",
               domain="positive"),
    # Not in Table 1: only the rigid-body plant (eqs. 12, 13) uses them.
    "Jr": Field("real", "kg m^2, rotor inertia of eq. (12); not given by the paper",
                domain="nonnegative", default=6.0e-5),
    "kf": Field("real", "N/(rad/s)^2, rotor thrust coefficient F = kf*Omega^2; not given by "
                "the paper", domain="positive", default=3.13e-5),
}


GUARDS_SCHEMA: dict[str, Field] = {
    "nonfinite": Field("boolean", "a non-finite input or result leaves the state untouched and "
                       "holds the last valid command", default=True),
    "cos_floor": Field("real", "floor of |cos(phi) cos(theta)| in the thrust's tilt "
                       "compensation (Assumption 2); 0 turns it off", domain="nonnegative",
                       default=0.1),
    "u_min": Field("reals", "lower limits of U1..U4; absent: no limits", length=4, default=()),
    "u_max": Field("reals", "upper limits of U1..U4; absent: no limits", length=4, default=()),
}


# The motors of a vehicle with a firmware (optional): one thrust curve, read by the firmware
# build (as -D flags), the virtual drone and the vehicle's thrust limit alike.
MOTORS_SCHEMA: dict[str, Field] = {
    "pwm_max": Field("real", "the highest PWM command the firmware sends (the board takes 0..511)",
                     domain="positive"),
    "thrust_k2": Field("real", "N per PWM^2 of one rotor's thrust F = k2 pwm^2 + k1 pwm",
                       domain="nonnegative"),
    "thrust_k1": Field("real", "N per PWM of one rotor's thrust F = k2 pwm^2 + k1 pwm",
                       domain="nonnegative", default=0.0),
}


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
    motors: Motors | None = None   # the optional [motors] table

    @property
    def params(self) -> Mapping[str, Any]:
        """The section of the selected law."""
        return self.law_sections[self.law]

    def normalized(self) -> dict[str, Any]:
        """Every resolved value (defaults filled in), independent of the file it came from."""
        top = {f.name: getattr(self, f.name) for f in fields(self)
               if f.name not in ("vehicle", "guards", "law_sections", "source", "motors")}
        top["vehicle"] = {f.name: getattr(self.vehicle, f.name) for f in fields(self.vehicle)}
        top["guards"] = {f.name: list(v) if isinstance(v := getattr(self.guards, f.name), tuple)
                         else v for f in fields(self.guards)}
        if self.motors is not None:
            top["motors"] = {f.name: getattr(self.motors, f.name) for f in fields(self.motors)}
        for law, section in sorted(self.law_sections.items()):
            top[law] = {k: list(v) if isinstance(v, tuple) else v for k, v in section.items()}
        return top

    def sha256(self) -> str:
        text = json.dumps(self.normalized(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def parse(raw: Mapping[str, Any], source: str, law_schemas: Mapping[str, Schema]) -> Config:
    """Validate a configuration table. `law_schemas` maps each known law to its section schema."""
    top_schema = dict(TOP_SCHEMA)
    top_schema["law"] = Field("choice", "the control law", choices=tuple(law_schemas))
    sections = {"vehicle": VEHICLE_SCHEMA, "guards": GUARDS_SCHEMA, "motors": MOTORS_SCHEMA,
                **law_schemas}
    flat = {k: v for k, v in raw.items() if k not in sections}
    for key, value in flat.items():
        if key not in top_schema:
            raise _unknown_key(key, list(top_schema) + list(sections), f"{source}: {key}")
    top = parse_section(flat, top_schema, "", source)
    if "vehicle" not in raw:
        raise UserError(f"{source}: [vehicle]: missing section (Table 1 parameters)")
    vehicle = parse_section(raw["vehicle"], VEHICLE_SCHEMA, "vehicle.", source)
    guards = parse_section(raw.get("guards", {}), GUARDS_SCHEMA, "guards.", source)
    if bool(guards["u_min"]) != bool(guards["u_max"]):
        missing = "u_max" if guards["u_min"] else "u_min"
        raise UserError(f"{source}: guards.{missing}: missing; u_min and u_max come together")
    for i, (lo, hi) in enumerate(zip(guards["u_min"], guards["u_max"])):
        if not lo < hi:
            raise UserError(f"{source}: guards.u_max[{i}]: {hi:g} is not above u_min[{i}] = "
                            f"{lo:g}")
    law_sections = {law: parse_section(raw[law], schema, f"{law}.", source)
                    for law, schema in law_schemas.items() if law in raw}
    motors = (Motors(**parse_section(raw["motors"], MOTORS_SCHEMA, "motors.", source))
              if "motors" in raw else None)
    if motors is not None and not (motors.pwm_max.is_integer() and motors.pwm_max <= 511):
        raise UserError(f"{source}: motors.pwm_max: expected a whole number up to 511 (a 9-bit "
                        f"speed command), got {motors.pwm_max:g}")
    cfg = Config(vehicle=Vehicle(**vehicle), guards=Guards(**guards), law_sections=law_sections,
                 source=source, motors=motors, **top)
    return with_law(cfg, top["law"], law_schemas[top["law"]])


def with_law(cfg: Config, law: str, schema: Schema) -> Config:
    """`cfg` with another law selected (same vehicle and step). A law whose section is absent
    takes its defaults, if every key has one."""
    sections = dict(cfg.law_sections)
    if law not in sections:
        if any(f.default is None for f in schema.values()):
            raise UserError(f"{cfg.source}: [{law}]: missing section (the parameters of "
                            f"law = \"{law}\")")
        sections[law] = parse_section({}, schema, f"{law}.", cfg.source)
    return replace(cfg, law=law, law_sections=sections)


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning every way it can fail into a `UserError` naming the file."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise UserError(f"{p}: no such configuration file") from None
    except IsADirectoryError:
        raise UserError(f"{p}: is a directory, not a configuration file") from None
    except OSError as exc:
        raise UserError(f"{p}: cannot read: {exc.strerror}") from None
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise UserError(f"{p}: not a text (UTF-8) file") from None
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{p}: not valid TOML: {exc}") from None


def shipped_config_path(name: str = "asmc") -> Path:
    """The path of a configuration shipped inside the package (`asmcgen/configs/NAME.toml`)."""
    return Path(str(resources.files("asmcgen") / "configs" / f"{name}.toml"))

"""`asmcgen tune`: every ASMC gain, bound and limit from the vehicle, its rotors and the step.

The rule, per channel i = z, phi, theta, psi with beta_i = m, Jx/L, Jy/L, Jz/f (the lumped
parameter that divides the channel's command, Sec. 3), in the terms of the paper's notes
(`NOTES.md`: with forward-Euler adaptation and a sampled law, the sliding dynamics contract by
1 - Ts k/beta per step):

1. Estimates. beta0 are the nominal lumped parameters beta1..beta8 of [vehicle]. Each physical
   parameter (m, L, Jx, Jy, Jz, f, kz) is known within +-u (`tuning.uncertainty`); the
   projection bounds beta_min, beta_max are the interval of each beta over that box.
2. Reaching gain. k_i = rho_i beta_i / Ts, so that the nominal per-step factor is
   1 - Ts k/beta = 1 - rho_i, with rho_i = min(tuning.contraction, beta_min,i / beta_i): for the
   lightest beta the projection allows, the factor with the boundary layer's gain (step 5) stays
   at or above -0.5, and it never exceeds 1 - rho_i beta_i / beta_max,i < 1.
3. Sliding slope. c_i = min(tuning.bandwidth_i, rho_i / (10 Ts), sqrt(a_i / (2 r_i))): at most
   the requested bandwidth; ten times slower than the reaching dynamics (k/beta) / 10; and a
   sliding motion e' = -c e from a step of r_i (`tuning.step`) whose peak acceleration c^2 r
   uses at most half of a_i, what the channel can accelerate either way about hover. For z that
   is the smaller of climbing, 4 thrust_max/m - g, and falling, g - 4 thrust_min/m: after a
   climb the sliding motion decelerates by letting the vehicle fall, which gravity bounds, not
   the rotors. For the angles, two rotors up and two down by the smaller margin of hover to
   the rotors' range. Sampled, the motion on s = 0 is e_{k+1} = (1 - Ts c) e_k, whose
   acceleration (e'_{k+1} - e'_k) / Ts = c^2 e_k peaks at c^2 r as well.
4. Adaptation. On the sliding surface the estimate of beta_i and s form a second-order loop
   (beta s' = -k s + beta_err w, beta_err' = -gamma s w) with its slow pole at gamma w^2/k;
   gamma = alpha c k / w^2 puts it at alpha c (`tuning.adaptation`, the estimates converge at a
   fraction of the sliding bandwidth). w is the regressor's scale: g for beta1; c^2 r for the
   inertias (c de + dd_ref, de about c r); c r for the drag (z'); (c r)^2 for the couplings (a
   product of two rates). Sampled, that loop has the factors 1 - rho/2 +- sqrt(rho^2/4 - mu)
   with mu = Ts^2 gamma w^2/beta = Ts alpha c rho; alpha is capped so that mu <= rho^2/4 (real,
   non-oscillating factors) for regressors up to five times their scale.
5. Disturbance bounds. delta_max = 2 beta d (`tuning.disturbance` d, accelerations), the
   projection of delta_hat. Boundary layer Phi = 2 Ts delta_max / (rho beta): inside it the
   switching term adds the gain delta_max/Phi, whose per-step share Ts delta_max/(Phi beta) is
   rho/2. lambda = alpha c delta_max / Phi: delta_hat rises to its bound within 1/(alpha c) s
   while |s| is at the boundary layer.
6. Command limits. U1 in [4 thrust_min, 4 thrust_max]; U2, U3, U4 (two rotors minus two, eq. 5)
   in +-2 (thrust_max - thrust_min).
7. Guards. cos_floor = max(0.1, m g / (4 thrust_max)): below that tilt cosine the hover thrust
   m g / (cos phi cos theta) is more than four rotors deliver, so dividing by a smaller cosine
   only saturates U1. The non-finite guard stays on.
8. The scenario. OUT writes the duration, window and bounds it is judged by (the defaults
   where IN leaves them out); without [scenario], a comment names the paper's section 4.1.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self

from . import config
from .config import (
    Guards,
    Motors,
    Section,
    TopLevel,
    Vehicle,
    parse_scenarios,
    parse_section,
    read_toml,
    schema,
)
from .errors import UserError
from .sim import SCENARIOS

AXES = ("z", "phi", "theta", "psi")


@config.section
class Tuning(Section):
    """[tuning]: the inputs of the rule (all optional)."""

    contraction: float = config.key(
        "largest rho = Ts k/beta, the share of s removed per step", domain="positive", default=0.5
    )
    bandwidth: tuple[float, ...] = config.key(
        "rad/s, the largest sliding slopes c of z, phi, theta, psi",
        length=4,
        domain="positive",
        default=(1.0, 4.0, 4.0, 4.0),
    )
    step: tuple[float, ...] = config.key(
        "the largest reference step of z (m), phi, theta, psi (rad) to fly "
        "within half the rotors' authority",
        length=4,
        domain="positive",
        default=(8.0, 0.5, 0.5, 0.5),
    )
    uncertainty: float = config.key(
        "relative uncertainty of every physical parameter, for the projection bounds, below 1",
        domain="positive",
        default=0.5,
    )
    disturbance: tuple[float, ...] = config.key(
        "bound of the disturbance accelerations of z (m/s^2), phi, theta, psi (rad/s^2)",
        length=4,
        domain="positive",
        default=(1.0, 1.0, 1.0, 1.0),
    )
    adaptation: float = config.key(
        "alpha: the estimates converge at alpha c", domain="positive", default=0.5
    )

    def validate(self, source: str, prefix: str) -> Self:
        if not self.uncertainty < 1:
            u = self.uncertainty
            raise UserError(f"{source}: {prefix}uncertainty: expected a number below 1, got {u:g}")
        return self


# The least guards.cos_floor `tune` writes: the configuration's default.
COS_FLOOR_LEAST = float(schema(Guards)["cos_floor"].default)

# The least `tuning.step` taken from a [scenario]: m, rad, rad, rad.
STEP_FLOOR = (1.0, 0.2, 0.2, 0.2)

# How much larger than its scale a regressor may get with the adaptation's sampled loop still
# real (step 4 of the rule).
REGRESSOR_MARGIN = 5.0


@dataclass
class Value:
    """A tuned value and the sentence saying how it was derived."""

    value: Any
    why: str


def _interval_div(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    """[a] / [b] for b > 0."""
    q = [x / y for x in a for y in b]
    return min(q), max(q)


def lumped(v: Vehicle) -> list[float]:
    """beta1..beta8 of Sec. 3 from the vehicle."""
    return [
        v.m,
        v.kz,
        v.Jx / v.L,
        (v.Jy - v.Jz) / v.L,
        v.Jy / v.L,
        (v.Jz - v.Jx) / v.L,
        v.Jz / v.f,
        (v.Jx - v.Jy) / v.f,
    ]


def lumped_bounds(v: Vehicle, u: float) -> list[tuple[float, float]]:
    """The interval of each beta when m, L, Jx, Jy, Jz, f, kz each lie within +-u."""
    iv = {
        k: (getattr(v, k) * (1 - u), getattr(v, k) * (1 + u))
        for k in ("m", "L", "Jx", "Jy", "Jz", "f", "kz")
    }
    # kz = 0 is common (no drag figure); give its estimate room of 1 % of m per m/s
    if v.kz == 0:
        iv["kz"] = (0.0, 0.01 * v.m)

    def diff(a, b):
        return (iv[a][0] - iv[b][1], iv[a][1] - iv[b][0])

    return [
        iv["m"],
        iv["kz"],
        _interval_div(iv["Jx"], iv["L"]),
        _interval_div(diff("Jy", "Jz"), iv["L"]),
        _interval_div(iv["Jy"], iv["L"]),
        _interval_div(diff("Jz", "Jx"), iv["L"]),
        _interval_div(iv["Jz"], iv["f"]),
        _interval_div(diff("Jx", "Jy"), iv["f"]),
    ]


def _authority(v: Vehicle) -> tuple[float, float, float, float]:
    """The acceleration each channel has either way about hover (m/s^2, rad/s^2): for z the
    smaller of climbing (4 thrust_max/m - g) and falling (g - 4 thrust_min/m, gravity against
    the least thrust); for the angles two rotors up and two down by the smaller margin of hover
    thrust mg/4 to the rotors' range, U = 4 margin."""
    hover = v.m * v.g / 4
    if not v.thrust_min < hover < v.thrust_max:
        raise UserError(
            f"vehicle.thrust_max: four rotors of [{v.thrust_min:g}, "
            f"{v.thrust_max:g}] N cannot hover m g = {v.m * v.g:.4g} N"
        )
    margin = min(v.thrust_max - hover, hover - v.thrust_min)
    az = min(4 * v.thrust_max - v.m * v.g, v.m * v.g - 4 * v.thrust_min) / v.m
    return (az, 4 * margin * v.L / v.Jx, 4 * margin * v.L / v.Jy, 4 * margin * v.f / v.Jz)


def _authority_doc(v: Vehicle, i: int) -> str:
    """What bounds channel i's acceleration in `_authority`, in words and numbers. For z the
    sliding motion after a climb decelerates by letting the vehicle fall: with the rotors at
    thrust_min the most it sinks is g - 4 thrust_min/m (gravity, not the rotors); after a
    descent it decelerates by climbing, at most 4 thrust_max/m - g."""
    a = _authority(v)[i]
    if i == 0:
        climb = 4 * v.thrust_max / v.m - v.g
        fall = v.g - 4 * v.thrust_min / v.m
        return (
            f"{a:.3g} m/s^2, the smaller of falling with the rotors at thrust_min "
            f"(g - 4 thrust_min/m = {fall:.3g}) and climbing with them at thrust_max "
            f"(4 thrust_max/m - g = {climb:.3g})"
        )
    lever = ("L", "L", "f")[i - 1]
    return (
        f"{a:.3g} rad/s^2, two rotors up and two down by the smaller margin of hover to the "
        f"rotors' range (4 margin {lever}/J)"
    )


def rule(v: Vehicle, Ts: float, t: Tuning) -> dict[str, Value]:
    """The tuned [asmc] values of `v` at step Ts, each with its derivation."""
    u, alpha0 = t.uncertainty, t.adaptation
    beta = lumped(v)
    bounds = lumped_bounds(v, u)
    main = (0, 2, 4, 6)  # beta1, beta3, beta5, beta7: what divides U_i
    second = (1, 3, 5, 7)  # beta2 (drag), beta4, beta6, beta8 (couplings)
    acc = _authority(v)
    rho, c, k, alpha, phi, dmax, lam = ([0.0] * 4 for _ in range(7))
    why_c, gamma, why_g = [""] * 4, [0.0] * 8, [""] * 8
    for i in range(4):
        b, (lo, _) = beta[main[i]], bounds[main[i]]
        rho[i] = min(t.contraction, lo / b)
        k[i] = rho[i] * b / Ts
        step = t.step[i]
        options = {
            "tuning.bandwidth": t.bandwidth[i],
            "(k/beta)/10": rho[i] / (10 * Ts),
            "rotors": math.sqrt(acc[i] / (2 * step)),
        }
        which = min(options, key=lambda name: options[name])
        c[i] = options[which]
        why_c[i] = {
            "tuning.bandwidth": "the requested bandwidth",
            "(k/beta)/10": "ten times slower than the reaching dynamics k/beta",
            "rotors": f"the sliding motion e' = -c e from a step of {step:g} "
            f"{('m', 'rad')[i > 0]} peaks at the "
            f"acceleration c^2 step = {c[i] ** 2 * step:.3g}, half of {_authority_doc(v, i)}",
        }[which]
        # step 4: cap alpha so that mu = Ts alpha c rho <= rho^2 / 4 with regressors
        # REGRESSOR_MARGIN times their scale
        cap = rho[i] / (4 * Ts * c[i] * REGRESSOR_MARGIN**2)
        alpha[i] = min(alpha0, cap)
        w = (v.g, c[i] ** 2 * step)[i > 0]
        r = (c[i] * step, (c[i] * step) ** 2)[i > 0]
        gamma[main[i]] = alpha[i] * c[i] * k[i] / w**2
        gamma[second[i]] = alpha[i] * c[i] * k[i] / r**2
        what_w = ("g, the hover regressor of beta1", f"c^2 step = {w:.3g}")[i > 0]
        what_r = (
            f"c step = {r:.3g} m/s, the drag's regressor z'",
            f"(c step)^2 = {r:.3g}, a product of two rates",
        )[i > 0]
        a_doc = f"alpha = {alpha[i]:.3g}" + (
            " (capped by the sampled loop)" if alpha[i] < alpha0 else ""
        )
        why_g[main[i]] = f"alpha c k / w^2, w = {what_w}, {a_doc}"
        why_g[second[i]] = f"alpha c k / w^2, w = {what_r}"
        dmax[i] = 2 * b * t.disturbance[i]
        phi[i] = 2 * Ts * dmax[i] / (rho[i] * b)
        lam[i] = alpha[i] * c[i] * dmax[i] / phi[i]
    names = ("m", "kz", "Jx/L", "(Jy-Jz)/L", "Jy/L", "(Jz-Jx)/L", "Jz/f", "(Jx-Jy)/f")
    return {
        "c": Value(c, "; ".join(f"{a}: {w}" for a, w in zip(AXES, why_c))),
        "k": Value(
            k,
            "rho beta / Ts: the per-step factor 1 - Ts k/beta is "
            + ", ".join(f"{1 - r:.3g}" for r in rho)
            + " (rho = min(contraction, beta_min/beta)), beta = "
            + ", ".join(f"{beta[j]:.4g}" for j in main),
        ),
        "gamma": Value(gamma, "; ".join(f"gamma{j + 1}: {why_g[j]}" for j in range(8))),
        "lambda": Value(
            lam,
            "alpha c delta_max / Phi: delta_hat reaches its bound in "
            + ", ".join(f"{1 / (a * cc):.3g}" for a, cc in zip(alpha, c))
            + " s at |s| = Phi",
        ),
        "switching": Value("sat", "Remark 1's saturation"),
        "boundary_layer": Value(
            phi,
            "2 Ts delta_max / (rho beta): the switching term's gain "
            "inside the layer removes rho/2 of s per step",
        ),
        "beta0": Value(beta, "the nominal " + ", ".join(names)),
        "delta0": Value([0.0] * 4, "the bounds are learnt from zero"),
        "beta_min": Value(
            [lo for lo, _ in bounds], f"the least of each beta with every parameter within -+{u:g}"
        ),
        "beta_max": Value(
            [hi for _, hi in bounds],
            f"the largest of each beta with every parameter within +-{u:g}",
        ),
        "delta_max": Value(
            dmax,
            "2 beta d, twice the stated disturbance " + ", ".join(f"{d:g}" for d in t.disturbance),
        ),
    }


class _Uncopyable(ValueError):
    """A value of the input that a TOML file of numbers, strings and lists cannot hold."""


def _fmt(x: Any, digits: int | None = None) -> str:
    """`x` as TOML: exactly as given (floats round-trip), or a tuned value to `digits`."""
    if isinstance(x, str):
        return json.dumps(x)  # a TOML basic string: quotes, backslashes, controls escaped
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_fmt(e, digits) for e in x) + "]"
    if isinstance(x, int):
        return str(x)
    if not isinstance(x, float):
        raise _Uncopyable(f"{x!r} is not a number, string, boolean or list")
    text = repr(x) if digits is None else f"{x:.{digits}g}"
    return text if any(ch in text for ch in ".en") else text + ".0"


# Tuned values are written to 10 digits: the rule's bands hold to 1e-9 as written.
TUNED_DIGITS = 10


def _comment(key: str, value: str, why: str) -> list[str]:
    """`key = value`, then its derivation as comment lines wrapped at 100 columns."""
    head = f"{key} = {value}"
    words, lines, line = why.split(), [], "#"
    for w in words:
        if len(line) + len(w) + 1 > 97:
            lines.append(line)
            line = "#"
        line += " " + w
    lines.append(line)
    return [head, *(f"  {ln}" for ln in lines)]


def tune(raw: dict[str, Any], source: str) -> str:
    """The text of the tuned configuration of `raw` (a TOML table that may omit [asmc])."""
    try:
        return _tuned_text(raw, source)
    except _Uncopyable as exc:  # a value copied as given (a date, an inline table)
        raise UserError(f"{source}: cannot be copied into the tuned file: {exc}") from None


def _tuned_text(raw: dict[str, Any], source: str) -> str:
    unknown = (
        set(raw)
        - set(schema(TopLevel))
        - {"vehicle", "guards", "asmc", "tuning", "lqr", "adrc", "scenario", "motors"}
    )
    if unknown:
        raise UserError(f"{source}: {sorted(unknown)[0]}: unknown key for `asmcgen tune`")
    if "vehicle" not in raw:
        raise UserError(f"{source}: [vehicle]: missing section (Table 1 parameters)")
    vehicle_raw = raw["vehicle"]
    motors = None
    if "motors" in raw:
        motors = parse_section(raw["motors"], Motors, "motors.", source)
        if isinstance(vehicle_raw, dict) and "thrust_max" not in vehicle_raw:
            # one thrust range: the curve's top is the rotor's (the firmware's mixer uses it)
            vehicle_raw = {**vehicle_raw, "thrust_max": motors.f_max}
    if isinstance(vehicle_raw, dict) and "thrust_max" not in vehicle_raw:
        raise UserError(
            f"{source}: vehicle.thrust_max: missing; `asmcgen tune` needs the most "
            f"thrust one rotor delivers (N)"
        )
    v = parse_section(vehicle_raw, Vehicle, "vehicle.", source)
    vd = v.as_dict()
    top = {k: raw[k] for k in ("name", "sample_time", "precision", "strict") if k in raw}
    parse_section({"law": "asmc", **top}, TopLevel, "", source, choices={"law": ("asmc",)})
    if raw.get("law", "asmc") != "asmc":
        raise UserError(f'{source}: law: `asmcgen tune` tunes law = "asmc", got {raw["law"]!r}')
    tuning_raw = (
        dict(raw.get("tuning", {})) if isinstance(raw.get("tuning", {}), dict) else raw["tuning"]
    )
    if "scenario" in raw and isinstance(tuning_raw, dict) and "step" not in tuning_raw:
        # the largest excursion of the configuration's own scenarios (waypoints included: they
        # add to the other terms), at least 1 m and 0.2 rad (the regressor scales of step 4
        # must not collapse for a hover)
        reach = [0.0] * 4
        for sc in parse_scenarios(raw["scenario"], source):
            for i, (a, b, r) in enumerate(zip(sc.step, sc.amplitude, sc.ramp)):
                moved = max((abs(row[1 + i]) for row in sc.waypoints), default=0.0)
                reach[i] = max(reach[i], abs(a) + abs(b) + abs(r) * sc.duration + moved)
        tuning_raw["step"] = [max(x, floor) for x, floor in zip(reach, STEP_FLOOR)]
    t = parse_section(tuning_raw, Tuning, "tuning.", source)
    Ts = float(raw["sample_time"])
    given = raw.get("asmc", {})
    if not isinstance(given, dict):
        raise UserError(f"{source}: asmc: expected a table, got {given!r}")
    try:
        tuned = rule(v, Ts, t)
    except UserError as e:  # the rule names the key; the file is named here
        raise UserError(f"{source}: {e}") from None

    out = [
        f"# Tuned by `asmcgen tune` from {Path(source).name}: every value of [asmc],",
        "# [guards] and [scenario] says how it was derived (the rule is in the README,",
        '# "Bringing your own vehicle"). Values given in the input are kept as given.',
    ]
    out += [
        ln.lstrip()
        for ln in _comment(
            "#",
            "",
            "tuning: "
            + ", ".join(
                f"{k} = {_fmt(list(x) if isinstance(x, tuple) else x, TUNED_DIGITS)}"
                for k, x in t.as_dict().items()
            ),
        )[1:]
    ]
    for key in ("name", "law", "precision", "sample_time", "strict"):
        if key == "law":
            out.append('law = "asmc"')
        elif key in raw:
            out.append(f"{key} = {_fmt(raw[key])}")
    out += ["", "[vehicle]"]
    for key in schema(Vehicle):
        if key == "thrust_max" and motors is not None and key not in raw["vehicle"]:
            out.append(
                f"{key} = {_fmt(vd[key], TUNED_DIGITS)}  # N: the [motors] curve at pwm_max = "
                f"{motors.pwm_max:g}"
            )
        elif key in vehicle_raw:
            out.append(f"{key} = {_fmt(vd[key])}")
        elif key == "thrust_min":
            out.append(f"{key} = {_fmt(vd[key])}  # the default: a rotor can stop")
    out += ["", "[asmc]  # channel order z, phi, theta, psi"]
    for key, val in tuned.items():
        if key in given:
            out.append(f"{key} = {_fmt(given[key])}  # as given in the input")
        else:
            out += _comment(key, _fmt(val.value, TUNED_DIGITS), val.why)
    for key, val in given.items():
        if key not in tuned:
            out.append(f"{key} = {_fmt(val)}  # as given in the input")
    guards = dict(raw.get("guards", {}))
    parse_section(guards, Guards, "guards.", source)
    out += ["", "[guards]"]
    lo, hi = v.rotor_limits()
    for key in schema(Guards):
        if key in guards:
            out.append(f"{key} = {_fmt(guards[key])}  # as given in the input")
        elif key == "nonfinite":
            out += _comment(
                key,
                "true",
                "on (the default): a non-finite input or result leaves the estimates untouched "
                "and holds the last valid command; turn it off only where the firmware checks "
                "every input and command itself (as ardrone2.toml's does)",
            )
        elif key == "cos_floor":
            floor, hover = cos_floor(v)
            out += _comment(
                key,
                _fmt(floor, TUNED_DIGITS),
                f"max({COS_FLOOR_LEAST:g}, m g / (4 thrust_max) = {hover:.4g}): below this "
                f"tilt cosine U1 = m g / (cos phi cos theta) about hover asks for more than "
                f"four rotors at thrust_max deliver, so a smaller floor only adds saturation; "
                f"it acts beyond {math.degrees(math.acos(floor)):.0f} deg of combined tilt "
                f"(Assumption 2)",
            )
        elif key == "u_min":
            out += _comment(
                key,
                _fmt(list(lo), TUNED_DIGITS),
                "U1 >= 4 thrust_min; U2, U3, U4 >= "
                "-2 (thrust_max - thrust_min), what four rotors deliver (eq. 5)",
            )
        elif key == "u_max":
            out += _comment(
                key,
                _fmt(list(hi), TUNED_DIGITS),
                "U1 <= 4 thrust_max; U2, U3, U4 <= 2 (thrust_max - thrust_min)",
            )
    out += _scenario_lines(raw, source)
    for section in ("motors", "lqr", "adrc"):
        if section in raw:
            out += ["", f"[{section}]"] + [f"{k} = {_fmt(x)}" for k, x in raw[section].items()]
    return "\n".join(out) + "\n"


def cos_floor(v: Vehicle) -> tuple[float, float]:
    """(guards.cos_floor, m g / (4 thrust_max)): the tilt cosine at which four rotors at
    thrust_max just carry the weight, at least COS_FLOOR_LEAST."""
    hover = v.m * v.g / (4 * v.thrust_max)
    return max(COS_FLOOR_LEAST, hover), hover


def _scenario_lines(raw: dict[str, Any], source: str) -> list[str]:
    """[scenario] as the input gives it, with the duration, window and bounds it is judged by
    written out; without one, a comment naming the paper's scenario that the gains and the
    design checks' nominal flight use."""
    paper = SCENARIOS["paper"]
    if "scenario" not in raw:
        return [
            "",
            "# No [scenario]: tuned for and flown on the paper's section 4.1 (`--scenario paper`),",
            f"# {paper.duration:g} s, judged over t in {list(paper.window)} s by max |e| <= "
            f"{', '.join(f'{b:g}' for b in paper.bounds)} (m, rad).",
        ]
    given = raw["scenario"]
    tables = given if isinstance(given, list) else [given]
    header = "[[scenario]]" if isinstance(given, list) else "[scenario]"
    out: list[str] = []
    for table, sc in zip(tables, parse_scenarios(given, source)):  # windows resolved
        out += ["", header] + [f"{key} = {_fmt(val)}" for key, val in table.items()]
        why = {
            "duration": (sc.duration, "the default flight length"),
            "window": (
                list(sc.window),
                f"the second half of the {sc.duration:g} s flight (the default): "
                "the tracking bounds apply once the steps are reached",
            ),
            "bounds": (
                list(sc.bounds),
                "the default: max |e| of 0.02 m in altitude and 0.01 rad on each angle "
                "over the window, what `sil`, `simulate` and `pil` require of ASMC",
            ),
        }
        for key, (val, text) in why.items():
            if key not in table:
                out += _comment(key, _fmt(val, TUNED_DIGITS), text)
    return out


def tune_file(path: str | Path) -> str:
    return tune(read_toml(path), str(path))

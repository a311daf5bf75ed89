"""From a law's `Program` to files: the Jinja2 context, the templates, stamps and atomic writes.

This room knows the law interface (`laws.base`), not any particular law. Templates get a plain
dictionary; every emitted file carries the generator version, the CasADi version and the SHA-256
of the normalized configuration, and no timestamp, so regenerating gives identical bytes.
"""

from __future__ import annotations

import difflib
import os
import shutil
import tempfile
import textwrap
from importlib import resources
from pathlib import Path

import casadi as ca
import jinja2

from .. import __version__
from ..cflags import C_OPTIMIZE, C_STANDARD, C_WARNINGS
from ..config import Config
from ..errors import UserError
from ..laws.base import (
    COMMAND_FIELDS,
    MEASUREMENT_FIELDS,
    REFERENCE_FIELDS,
    STATUS_BITS,
    Assign,
    CommandField,
    Constant,
    Flag,
    Let,
    MeasurementField,
    Program,
    ReferenceField,
    Section,
    StateElement,
    Target,
)
from ..targets import TARGETS
from .printer import Printer, wrap

# stamped into every file
CASADI_VERSION: str = ca.__version__  # type: ignore[attr-defined]  # casadi's stubs omit it

# One template per output file: (template, file name pattern).
OUTPUTS = (("law.h.j2", "{name}.h"), ("law.c.j2", "{name}.c"), ("Makefile.j2", "Makefile"),
           ("CMakeLists.txt.j2", "CMakeLists.txt"),
           ("toolchain-ardrone2.cmake.j2", "toolchain-ardrone2.cmake"))

FIELD_DOCS = {
    "z": "altitude, m", "phi": "roll angle, rad", "theta": "pitch angle, rad",
    "psi": "yaw angle, rad", "dz": "vertical speed, m/s", "dphi": "roll rate, rad/s",
    "dtheta": "pitch rate, rad/s", "dpsi": "yaw rate, rad/s",
    "ddz": "vertical acceleration, m/s^2", "ddphi": "roll acceleration, rad/s^2",
    "ddtheta": "pitch acceleration, rad/s^2", "ddpsi": "yaw acceleration, rad/s^2",
}
COMMAND_DOCS = {
    "U1": "total thrust F1+F2+F3+F4, N (eq. 5)",
    "U2": "roll input F1+F3-F2-F4, N; roll moment L*U2 (eq. 11)",
    "U3": "pitch input F3+F4-F1-F2, N; pitch moment L*U3 (eq. 11)",
    "U4": "yaw input F1+F4-F2-F3, N; yaw moment f*U4 (eq. 11)",
}
# The step function's pointer arguments, through which the law's inputs and outputs are spelled.
MEASUREMENT_ARG = "y"
REFERENCE_ARG = "ref"
COMMAND_ARG = "u"
STATE_ARG = "state"
# With the non-finite guard the step computes into these locals and commits them at the end.
GUARDED_COMMAND = "cmd"
GUARDED_STATE = "next"

_COMMENT_COLUMN = 56
LINE_LIMIT = 110      # of every generated line
_INDENT = 4           # of a statement in a function body


def templates_dir() -> Path:
    """`templates/` inside an installed wheel, else the top-level one of a source checkout."""
    packaged = Path(str(resources.files("asmcgen"))) / "templates"
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parents[2] / "templates"


def environment() -> jinja2.Environment:
    """The one Jinja2 environment over templates/: strict, no autoescape (C, not HTML)."""
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir())),
        undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
        trim_blocks=True, lstrip_blocks=True, autoescape=False)


def comment(doc: str, width: int) -> list[str]:
    """A C comment of `doc` in lines of at most `width` characters."""
    text = textwrap.wrap(doc, width - 6) or [""]
    if len(text) == 1:
        return [f"/* {text[0]} */"]
    return [f"/* {text[0]}"] + [f" * {t}" for t in text[1:-1]] + [f" * {text[-1]} */"]


def _with_comment(code: str, doc: str, width: int = LINE_LIMIT - _INDENT) -> list[str]:
    """`code` with `doc` beside it at the comment column when both fit on one line, else the
    comment above; a statement longer than the line is broken (`printer.wrap`)."""
    if doc and len(code) < width:
        column = max(_COMMENT_COLUMN, len(code) + 1)
        if column + len(doc) + 6 <= width:
            return [f"{code.ljust(column)}/* {doc} */"]
    return (comment(doc, width) if doc else []) + wrap(code, width)


def state_member(e: StateElement, struct: str = f"{STATE_ARG}->") -> str:
    return f"{struct}{e.array}[{e.index}]"


def spell_input(ref: MeasurementField | ReferenceField | StateElement) -> str:
    """A law's input as the step function reads it from its arguments."""
    if isinstance(ref, MeasurementField):
        return f"{MEASUREMENT_ARG}->{ref.field}"
    if isinstance(ref, ReferenceField):
        return f"{REFERENCE_ARG}->{ref.field}"
    return state_member(ref)


def spell_target(target: Target, guarded: bool) -> str:
    """Where an assignment writes: the caller's structs, or the guard's locals."""
    if isinstance(target, CommandField):
        return f"{GUARDED_COMMAND}.{target.field}" if guarded else f"{COMMAND_ARG}->{target.field}"
    return state_member(target, f"{GUARDED_STATE}." if guarded else f"{STATE_ARG}->")


def _body(program: Program, printer: Printer, status_prefix: str, guarded: bool
          ) -> list[dict]:
    """The step function's statements, grouped under the program's section headings.

    Unguarded, a state value that no statement reads after its own update is spelled as the
    struct member (`state->beta[0]`) wherever it is read: the compiler then loads it where it is
    used and keeps nothing live across the math calls. Any other state value is loaded into a
    named local just before its first reader, so that reads after its update still see the value
    held at this step.

    Guarded (the non-finite guard), the step writes its command and new state into the locals
    `cmd` and `next`, committed only when every value is finite; every read of the state is then
    of the struct, which still holds this step's values."""
    statements = [s for s in program.statements if not isinstance(s, Section)]
    readers: dict[str, list[int]] = {}
    for k, s in enumerate(statements):
        for v in ca.symvar(s.expr):
            readers.setdefault(v.name(), []).append(k)
    updated_at = {s.target: k for k, s in enumerate(statements) if isinstance(s, Assign)}
    pending: dict[str, str] = {}
    for name, ref in program.inputs.items():
        if not isinstance(ref, StateElement):
            printer.spelling[name] = spell_input(ref)
            continue
        last_read = max(readers.get(name, [-1]))
        if guarded or last_read <= updated_at.get(ref, len(statements)):
            printer.spelling[name] = spell_input(ref)
        else:
            pending[name] = spell_input(ref)

    blocks: list[dict] = [{"title": "", "lines": []}]
    for st in program.statements:
        if isinstance(st, Section):
            blocks.append({"title": st.title, "lines": []})
            continue
        used = {v.name() for v in ca.symvar(st.expr)}
        for n in [n for n in pending if n in used]:
            blocks[-1]["lines"].append(f"const {printer.real} {n} = {pending.pop(n)};")
        if isinstance(st, Flag):
            temps, cond = printer.condition(st.expr)
            code = f"if ({cond}) status |= {status_prefix}{st.bit};"
            blocks[-1]["lines"] += [w for t in temps for w in wrap(t, LINE_LIMIT - _INDENT)]
            blocks[-1]["lines"] += _with_comment(code, st.doc)
            continue
        lvalue, declare = ((st.sym.name(), True) if isinstance(st, Let)
                           else (spell_target(st.target, guarded), False))
        lines = printer.assignments([(lvalue, st.expr, declare)])
        width = LINE_LIMIT - _INDENT
        blocks[-1]["lines"] += [w for line in lines[:-1] for w in wrap(line, width)]
        blocks[-1]["lines"] += _with_comment(lines[-1], st.doc)
    return [b for b in blocks if b["lines"]]


def _guards_doc(cfg: Config) -> list[str]:
    g = cfg.guards
    out = [f"non-finite guard: {'on' if g.nonfinite else 'off'}",
           f"floor of |cos(phi) cos(theta)|: {g.cos_floor:g}" if g.cos_floor > 0
           else "floor of |cos(phi) cos(theta)|: off"]
    if g.limits:
        out.append("command limits: " + ", ".join(f"U{i + 1} in [{lo:g}, {hi:g}]"
                                                  for i, (lo, hi) in enumerate(g.limits)))
    else:
        out.append("command limits: none")
    return out


# The names after the prefix that the C API and the printer's helpers already use.
_PREFIXED_API = frozenset(("real", "measurement", "reference", "command", "state", "initialize",
                           "step", "sign", "min", "max", "batch", "trajectory"))


def _status_lines(cfg: Config) -> list[str]:
    """The header's status bits: each #define with its meaning beside it or above it."""
    NAME = cfg.name.upper()
    # each guard's description kept on one line: its spaces do not break while wrapping
    guards = "; ".join(g.replace(" ", "\0") for g in _guards_doc(cfg))
    out = [line.replace("\0", " ") for line in comment(
        f"Status bits of {cfg.name}_step. Guards of this configuration: {guards}.", LINE_LIMIT)]
    out.append(f"#define {NAME}_STATUS_OK 0u /* nothing unusual */")
    for bit, (value, doc) in STATUS_BITS.items():
        line = f"#define {NAME}_STATUS_{bit} {value}u"
        out += ([f"{line} /* {doc} */"] if len(line) + len(doc) + 7 <= LINE_LIMIT
                else comment(doc, LINE_LIMIT) + [line])
    return out


def _constant_line(printer: Printer, c: Constant) -> str:
    code = (f"static const {printer.real} {printer.spelling[c.name]} = "
            f"{printer.literal(c.value)};")
    if len(code) + len(c.doc) + 7 <= LINE_LIMIT:
        return f"{code} /* {c.doc} */"
    return "\n".join(comment(c.doc, LINE_LIMIT) + wrap(code, LINE_LIMIT))


def context(cfg: Config, program: Program) -> dict:
    """The plain-data context every template renders from."""
    real = f"{cfg.name}_real"
    printer = Printer(real=real, precision=cfg.precision, helper_prefix=f"{cfg.name}_")
    # File-scope constants carry the configuration's prefix, like the helpers and the types,
    # so that no two generated files linked together clash.
    for c in program.constants:
        if c.name in _PREFIXED_API:
            raise ValueError(f"constant {c.name!r} would be spelled like {cfg.name}_{c.name} of "
                             f"the C API")
        printer.spelling[c.name] = f"{cfg.name}_{c.name}"
    guarded = cfg.guards.nonfinite
    body = _body(program, printer, f"{cfg.name.upper()}_STATUS_", guarded)
    updates = [st.target for st in program.statements
               if isinstance(st, Assign) and isinstance(st.target, StateElement)]
    state_used = guarded or bool(set(program.state_names()) & program.symbols_used()) or updates
    return {
        "name": cfg.name,
        "NAME": cfg.name.upper(),
        "real": real,
        "precision": cfg.precision,
        "law_title": program.title,
        "generator_version": __version__,
        "casadi_version": CASADI_VERSION,
        "config_sha256": cfg.sha256(),
        "sample_time": printer.literal(cfg.sample_time),
        "sample_time_doc": repr(cfg.sample_time),
        "measurement": [(f, FIELD_DOCS[f]) for f in MEASUREMENT_FIELDS],
        "reference": [(f, FIELD_DOCS[f]) for f in REFERENCE_FIELDS],
        "command": [(f, COMMAND_DOCS[f]) for f in COMMAND_FIELDS],
        "states": [{"name": a.name, "size": len(a.element_names), "doc": a.doc,
                    "initial": [printer.literal(v) for v in a.initial]} for a in program.states],
        "constants": [_constant_line(printer, c) for c in program.constants],
        "state_unused": not state_used,
        "guarded": guarded,
        "zero": printer.literal(0.0),
        "inputs": [f"{MEASUREMENT_ARG}->{f}" for f in MEASUREMENT_FIELDS]
                  + [f"{REFERENCE_ARG}->{f}" for f in REFERENCE_FIELDS],
        "commits": [(state_member(e), state_member(e, f"{GUARDED_STATE}.")) for e in updates],
        "status_bits": [(b, v, d) for b, (v, d) in STATUS_BITS.items()],
        "status_lines": _status_lines(cfg),
        "guards_doc": _guards_doc(cfg),
        "body": body,
        "helpers": printer.helpers(),
        "c_standard": C_STANDARD,
        "c_warnings": " ".join(C_WARNINGS),
        "c_optimize": C_OPTIMIZE,
        "target": TARGETS["ardrone2"],
    }


def render(cfg: Config, program: Program) -> dict[str, str]:
    """File name -> content of every generated file."""
    env = environment()
    ctx = context(cfg, program)
    return {pattern.format(name=cfg.name): env.get_template(tpl).render(ctx)
            for tpl, pattern in OUTPUTS}


def write_atomically(files: dict[str, str | bytes], target: Path) -> None:
    """Replace directory `target` by exactly `files`; on any failure `target` is left as it was."""
    target = Path(target)
    parent = target.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=parent))
    except OSError as exc:
        raise UserError(f"{parent}: cannot write there: {exc.strerror}") from None
    try:
        for name, content in files.items():
            if isinstance(content, bytes):
                (tmp / name).write_bytes(content)
            else:
                (tmp / name).write_text(content, encoding="utf-8", newline="\n")
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=parent))
            os.replace(target, old / target.name)
            os.replace(tmp, target)
            shutil.rmtree(old)
        else:
            os.replace(tmp, target)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise UserError(f"{target}: cannot write: {exc.strerror}") from None


def stale_diff(files: dict[str, str], target: Path) -> str:
    """A unified diff from what is in `target` to `files`; empty when every generated file is
    there with exactly that content. Other files (build products of the generated Makefile) are
    not compared."""
    out: list[str] = []
    for name in sorted(files):
        path = Path(target) / name
        try:
            old = path.read_text(encoding="utf-8") if path.is_file() else ""
        except (OSError, UnicodeDecodeError):
            old = "<unreadable>\n"
        if old != files[name]:
            out += difflib.unified_diff(old.splitlines(True), files[name].splitlines(True),
                                        f"{path} (on disk)", f"{path} (regenerated)")
    return "".join(out)

"""From a law's `Program` to files: the Jinja2 context, the templates, stamps and atomic writes.

This room knows the law interface (`laws.base`), not any particular law. Templates get a plain
dictionary; every emitted file carries the generator version, the CasADi version and the SHA-256
of the normalized configuration, and no timestamp, so regenerating gives identical bytes.
"""

from __future__ import annotations

import difflib
import os
import re
import textwrap
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path

import casadi as ca
import jinja2

from .. import __version__
from ..atomic import replace_folder
from ..cflags import C_OPTIMIZE, C_STANDARD, C_WARNINGS
from ..config import FLT_MAX, FLT_MIN, Config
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
    Statement,
    Target,
)
from ..targets import DEFAULT_TARGET, TARGETS
from ..targets import Target as Machine
from .printer import Printer, wrap

# stamped into every file
CASADI_VERSION: str = ca.__version__  # type: ignore[attr-defined]  # casadi's stubs omit it

# One template per output file: (template, file name pattern). These every target gets; a
# target adds its own (`targets.Target.templates`, such as a CMake toolchain file).
OUTPUTS = (
    ("law.h.j2", "{name}.h"),
    ("law.c.j2", "{name}.c"),
    ("Makefile.j2", "Makefile"),
    ("CMakeLists.txt.j2", "CMakeLists.txt"),
)

FIELD_DOCS = {
    "z": "altitude, m",
    "phi": "roll angle, rad",
    "theta": "pitch angle, rad",
    "psi": "yaw angle, rad",
    "dz": "vertical speed, m/s",
    "dphi": "roll rate, rad/s",
    "dtheta": "pitch rate, rad/s",
    "dpsi": "yaw rate, rad/s",
    "ddz": "vertical acceleration, m/s^2",
    "ddphi": "roll acceleration, rad/s^2",
    "ddtheta": "pitch acceleration, rad/s^2",
    "ddpsi": "yaw acceleration, rad/s^2",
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
LINE_LIMIT = 110  # of every generated line
_INDENT = 4  # of a statement in a function body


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
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        trim_blocks=True,
        lstrip_blocks=True,
        autoescape=False,
    )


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


def _clamp_chain(expr: ca.SX, constants: set[str]) -> tuple[ca.SX, list[tuple[int, ca.SX]]]:
    """`expr` without the clamps around it: fmin/fmax of a value with a constant (a command
    limit, a projection bound). Returns (the raw value, the clamps from the inside out)."""
    chain = []
    while expr.n_dep() == 2 and expr.op() in (ca.OP_FMIN, ca.OP_FMAX):
        a, b = expr.dep(0), expr.dep(1)
        is_const = [d.is_constant() or (d.is_symbolic() and d.name() in constants) for d in (a, b)]
        if is_const == [True, False]:
            chain.append((expr.op(), a))
            expr = b
        elif is_const == [False, True]:
            chain.append((expr.op(), b))
            expr = a
        else:
            break
    return expr, chain[::-1]


def _unclamped(program: Program) -> tuple[list, list[str]]:
    """The statements of a guarded step with the raw value of every clamped result named, and
    the C names of every result as it is before any clamp or projection. The non-finite guard
    tests those, so that no clamp can turn an overflow into a finite command or estimate."""
    constants = {c.name for c in program.constants}
    lets = {st.sym.name(): st.expr for st in program.statements if isinstance(st, Let)}
    element = {
        StateElement(a.name, i): n for a in program.states for i, n in enumerate(a.element_names)
    }
    out: list[Statement] = []
    raw_commands: list[str] = []
    raw_states: list[str] = []
    for st in program.statements:
        if not isinstance(st, Assign):
            out.append(st)
            continue
        is_state = isinstance(st.target, StateElement)
        raw_names = raw_states if is_state else raw_commands
        expr = st.expr
        if expr.is_symbolic() and expr.name() in lets:  # a command's `U1_limited`
            raw, chain = _clamp_chain(lets[expr.name()], constants)
        else:
            raw, chain = _clamp_chain(expr, constants)
        if not chain:
            out.append(st)
            raw_names.append(spell_target(st.target, guarded=True))
        elif raw.is_symbolic():
            out.append(st)
            raw_names.append(raw.name())
        else:  # a projection: name the value before it
            name = element[st.target] if isinstance(st.target, StateElement) else st.target.field
            sym = ca.SX.sym(f"{name}_raw")
            rebuilt = sym
            for op, bound in chain:
                rebuilt = ca.fmin(bound, rebuilt) if op == ca.OP_FMIN else ca.fmax(bound, rebuilt)
            out += [Let(sym, raw, "before its projection"), Assign(st.target, rebuilt, st.doc)]
            raw_names.append(sym.name())
    return out, raw_commands + raw_states


def _body(
    program: Program,
    printer: Printer,
    status_prefix: str,
    guarded: bool,
    all_statements: list | None = None,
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
    all_statements = program.statements if all_statements is None else all_statements
    statements = [st for st in all_statements if not isinstance(st, Section)]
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
    for st in all_statements:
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
        lvalue, declare = (
            (st.sym.name(), True)
            if isinstance(st, Let)
            else (spell_target(st.target, guarded), False)
        )
        lines = printer.assignments([(lvalue, st.expr, declare)])
        width = LINE_LIMIT - _INDENT
        blocks[-1]["lines"] += [w for line in lines[:-1] for w in wrap(line, width)]
        blocks[-1]["lines"] += _with_comment(lines[-1], st.doc)
    return [b for b in blocks if b["lines"]]


def _guards_doc(cfg: Config) -> list[str]:
    g = cfg.guards
    out = [
        f"non-finite guard: {'on' if g.nonfinite else 'off'}",
        f"floor of |cos(phi) cos(theta)|: {g.cos_floor:g}"
        if g.cos_floor > 0
        else "floor of |cos(phi) cos(theta)|: off",
    ]
    if g.limits:
        out.append(
            "command limits: "
            + ", ".join(f"U{i + 1} in [{lo:g}, {hi:g}]" for i, (lo, hi) in enumerate(g.limits))
        )
    else:
        out.append("command limits: none")
    return out


# The names after the prefix that the C API and the printer's helpers already use.
_PREFIXED_API = frozenset(
    (
        "real",
        "measurement",
        "reference",
        "command",
        "state",
        "initialize",
        "step",
        "sign",
        "min",
        "max",
        "batch",
        "trajectory",
    )
)


def _status_lines(cfg: Config) -> list[str]:
    """The header's status bits: each #define with its meaning beside it or above it."""
    NAME = cfg.name.upper()
    # each guard's description kept on one line: its spaces do not break while wrapping
    guards = "; ".join(g.replace(" ", "\0") for g in _guards_doc(cfg))
    out = [
        line.replace("\0", " ")
        for line in comment(
            f"Status bits of {cfg.name}_step. Guards of this configuration: {guards}.", LINE_LIMIT
        )
    ]
    out.append(f"#define {NAME}_STATUS_OK 0u /* nothing unusual */")
    for bit, (value, doc) in STATUS_BITS.items():
        line = f"#define {NAME}_STATUS_{bit} {value}u"
        out += (
            [f"{line} /* {doc} */"]
            if len(line) + len(doc) + 7 <= LINE_LIMIT
            else comment(doc, LINE_LIMIT) + [line]
        )
    return out


def _constant_line(printer: Printer, c: Constant) -> str:
    code = f"static const {printer.real} {printer.spelling[c.name]} = {printer.literal(c.value)};"
    if len(code) + len(c.doc) + 7 <= LINE_LIMIT:
        return f"{code} /* {c.doc} */"
    return "\n".join(comment(c.doc, LINE_LIMIT) + wrap(code, LINE_LIMIT))


# The C API's identifiers per configuration, and the step function's own locals.
_API_SUFFIXES = ("real", "measurement", "reference", "command", "state", "step", "initialize")
_STEP_LOCALS = ("state", "y", "ref", "u", "status", "inputs", "cmd", "next", "results")


def _check_names(cfg: Config, program: Program, printer: Printer) -> None:
    """Refuse a `name` that makes two identifiers of the generated C the same, such as the
    inline helper `U1_min` of name = "U1" and the command limit `U1_min`."""
    owners: dict[str, str] = {}
    declared = [(f"{cfg.name}_{s}", "the C API") for s in _API_SUFFIXES]
    helpers = [re.search(r"(\w+)\(", h.split("static inline", 1)[1]) for h in printer.helpers()]
    declared += [(m.group(1), "an inline helper") for m in helpers if m is not None]
    declared += [
        (printer.spelling.get(c.name, c.name), "a parameter of the law") for c in program.constants
    ]
    declared += [
        (st.sym.name(), "a value of the step") for st in program.statements if isinstance(st, Let)
    ]
    declared += [(n, "a local of the step") for n in _STEP_LOCALS]
    for ident, what in declared:
        if ident in owners and owners[ident] != what:
            raise UserError(
                f"{cfg.source}: name: {cfg.name!r} makes {what} and "
                f"{owners[ident]} both '{ident}' in the generated C; choose "
                f"another name"
            )
        owners.setdefault(ident, what)


def _check_float_literals(cfg: Config, program: Program) -> None:
    """With precision = "float", every constant the law computed (a baseline's designed gains,
    not only the configured values, which `config.parse` checks) must be a normal float."""
    if cfg.precision != "float":
        return
    values = [(c.name, c.value) for c in program.constants]
    values += [
        (f"the initial {a.name}[{i}]", v) for a in program.states for i, v in enumerate(a.initial)
    ]
    for what, v in values:
        if v != 0 and not FLT_MIN <= abs(v) <= FLT_MAX:
            raise UserError(
                f"{cfg.source}: {what} = {v:g} is not a normal float (its magnitude "
                f"must lie in [{FLT_MIN:.7g}, {FLT_MAX:.7g}]); precision = "
                f'"float" cannot hold this configuration'
            )


def machine(target: str | Machine | None) -> Machine:
    """The target named (or given), or the default target when None."""
    if isinstance(target, Machine):
        return target
    return TARGETS[DEFAULT_TARGET if target is None else target]


def outputs(cfg: Config, target: Machine) -> tuple[tuple[str, str], ...]:
    """(template, file name) of every file generated for `target`."""
    return tuple(
        (tpl, pattern.format(name=cfg.name, target=target.name))
        for tpl, pattern in OUTPUTS + target.templates
    )


def context(cfg: Config, program: Program, target: str | Machine | None = None) -> dict:
    """The plain-data context every template renders from, for `target` (default: the default
    target's)."""
    board = machine(target)
    real = f"{cfg.name}_real"
    printer = Printer(real=real, precision=cfg.precision, helper_prefix=f"{cfg.name}_")
    # File-scope constants carry the configuration's prefix, like the helpers and the types,
    # so that no two generated files linked together clash.
    for c in program.constants:
        if c.name in _PREFIXED_API:
            raise ValueError(
                f"constant {c.name!r} would be spelled like {cfg.name}_{c.name} of the C API"
            )
        printer.spelling[c.name] = f"{cfg.name}_{c.name}"
    guarded = cfg.guards.nonfinite
    statements, checked = _unclamped(program) if guarded else (program.statements, [])
    body = _body(program, printer, f"{cfg.name.upper()}_STATUS_", guarded, statements)
    _check_names(cfg, program, printer)
    _check_float_literals(cfg, program)
    updates = [
        st.target
        for st in program.statements
        if isinstance(st, Assign) and isinstance(st.target, StateElement)
    ]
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
        "states": [
            {
                "name": a.name,
                "size": len(a.element_names),
                "doc": a.doc,
                "initial": [printer.literal(v) for v in a.initial],
            }
            for a in program.states
        ],
        "constants": [_constant_line(printer, c) for c in program.constants],
        "state_unused": not state_used,
        "guarded": guarded,
        "zero": printer.literal(0.0),
        "inputs": [f"{MEASUREMENT_ARG}->{f}" for f in MEASUREMENT_FIELDS]
        + [f"{REFERENCE_ARG}->{f}" for f in REFERENCE_FIELDS],
        "commits": [(state_member(e), state_member(e, f"{GUARDED_STATE}.")) for e in updates],
        "checked": checked,
        "status_bits": [(b, v, d) for b, (v, d) in STATUS_BITS.items()],
        "status_lines": _status_lines(cfg),
        "guards_doc": _guards_doc(cfg),
        "body": body,
        "helpers": printer.helpers(),
        "c_standard": C_STANDARD,
        "c_warnings": " ".join(C_WARNINGS),
        "c_optimize": C_OPTIMIZE,
        "target": board,
        # the CMake toolchain file generated beside, if the target has one
        "toolchain": next(
            (f for _, f in outputs(cfg, board)[len(OUTPUTS) :] if f.endswith(".cmake")), None
        ),
    }


def render(cfg: Config, program: Program, target: str | Machine | None = None) -> dict[str, str]:
    """File name -> content of every file generated for `target` (default: the default
    target)."""
    env = environment()
    board = machine(target)
    ctx = context(cfg, program, board)
    return {name: env.get_template(tpl).render(ctx) for tpl, name in outputs(cfg, board)}


# Left in every output folder that `write_atomically` writes (but the generated code's), listing
# the files written with it: the next write may replace those, and refuses a folder holding
# anything else (a file the user added since is theirs).
OUTPUT_MARKER = ".asmcgen-output"
_MARKER_HEADER = "written by asmcgen; the next run replaces the files listed below\n"


def _listed(target: Path) -> set[str]:
    """The names the OUTPUT_MARKER of `target` lists: empty without one (or an unreadable one)."""
    try:
        text = (target / OUTPUT_MARKER).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return set()
    return {line for line in text.splitlines()[1:] if line}


def check_replaceable(target: Path, names: Iterable[str]) -> None:
    """Refuse an existing folder that holds anything but `names` and what its OUTPUT_MARKER says
    an earlier run wrote: a file of the user's own, which replacing the folder would lose."""
    target = Path(target)
    if target.is_dir() and not target.is_symlink():
        old = set(os.listdir(target))
        foreign = sorted(old - set(names) - _listed(target) - {OUTPUT_MARKER})
        if foreign:
            more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
            raise UserError(
                f"{target}: holds {foreign[0]!r}{more}, which asmcgen did not write; "
                f"name a new or empty folder, or move them away"
            )


def check_generated_folder(target: Path, names: Iterable[str]) -> None:
    """Refuse an existing, non-empty folder in which none of the generated files `names` is
    there with asmcgen's stamp (nor the OUTPUT_MARKER of another asmcgen output): it is not an
    earlier copy of this code (whose folder is replaced whole, its build products with it) but
    a folder of the user's that a configuration's name happens to match."""
    target = Path(target)
    held = os.listdir(target) if target.is_dir() and not target.is_symlink() else []
    if not held:
        return
    if OUTPUT_MARKER in held:  # another command's output: its own rule
        check_replaceable(target, names)
        return
    for name in names:
        try:
            with open(target / name, encoding="utf-8", errors="replace") as fh:
                head = fh.read(400)
        except OSError:
            continue
        if "Generated by asmcgen" in head:
            return
    raise UserError(
        f"{target}: holds files but no code asmcgen generated ({', '.join(sorted(names))}); "
        f"name another output folder, or move them away"
    )


def write_atomically(
    files: Mapping[str, str | bytes], target: Path, *, replace_foreign: bool = False
) -> None:
    """Replace the folder `target` by exactly `files`. At every instant, whatever happens to this
    process (an error, Ctrl-C, SIGKILL) and however many write the same folder at once, `target`
    is either the old complete folder or the new one. See `atomic.replace_folder`.

    An existing folder holding anything that neither `files` nor its OUTPUT_MARKER names is
    refused, so that `-o` at a folder of the user's own, or a file added to an earlier output,
    loses nothing. `replace_foreign` (the generated code's folder, committed without a marker)
    replaces it whatever it holds."""
    target = Path(target)
    if not replace_foreign:
        check_replaceable(target, files)
        files = {**files, OUTPUT_MARKER: _MARKER_HEADER + "".join(f"{n}\n" for n in sorted(files))}

    def fill(folder: Path) -> None:
        for name, content in files.items():
            if isinstance(content, bytes):
                (folder / name).write_bytes(content)
            else:
                (folder / name).write_text(content, encoding="utf-8", newline="\n")

    replace_folder(Path(target), fill)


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
            out += difflib.unified_diff(
                old.splitlines(True),
                files[name].splitlines(True),
                f"{path} (on disk)",
                f"{path} (regenerated)",
            )
    return "".join(out)

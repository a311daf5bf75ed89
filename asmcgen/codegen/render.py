"""From a law's `Program` to files: the Jinja2 context, the templates, stamps and atomic writes.

This room knows the law interface (`laws.base`), not any particular law. Templates get a plain
dictionary; every emitted file carries the generator version, the CasADi version and the SHA-256
of the normalized configuration, and no timestamp, so regenerating gives identical bytes.
"""

from __future__ import annotations

import difflib
import re
from importlib import resources
from pathlib import Path

import casadi as ca
import jinja2

from .. import __version__
from ..config import FLT_MAX, FLT_MIN, Config
from ..atomic import replace_folder
from ..errors import UserError
from ..laws.base import (COMMAND_ARG, COMMAND_FIELDS, MEASUREMENT_ARG, MEASUREMENT_FIELDS,
                         REFERENCE_ARG, REFERENCE_FIELDS, STATE_ARG, STATUS_BITS, Assign, Flag,
                         Let, Program, Section)
from ..targets import TARGETS
from .printer import Printer

# The C dialect of every generated file, shared by the generated Makefile and the Python harness.
C_STANDARD = "-std=c99"
C_WARNINGS = ("-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wdouble-promotion", "-Wshadow",
              "-Werror")
C_OPTIMIZE = "-O2"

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
_COMMENT_COLUMN = 56
_LINE_LIMIT = 110


def templates_dir() -> Path:
    """`templates/` inside an installed wheel, else the top-level one of a source checkout."""
    packaged = Path(str(resources.files("asmcgen"))) / "templates"
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parents[2] / "templates"


def _environment() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir())),
        undefined=jinja2.StrictUndefined, keep_trailing_newline=True,
        trim_blocks=True, lstrip_blocks=True, autoescape=False)


def _with_comment(code: str, doc: str) -> list[str]:
    if not doc:
        return [code]
    column = max(_COMMENT_COLUMN, len(code) + 1)
    if column + len(doc) + 6 <= _LINE_LIMIT:
        return [f"{code.ljust(column)}/* {doc} */"]
    return [f"/* {doc} */", code]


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
    element = {f"{STATE_ARG}->{a.name}[{i}]": n for a in program.states
               for i, n in enumerate(a.element_names)}
    out, raw_commands, raw_states = [], [], []
    for st in program.statements:
        if not isinstance(st, Assign):
            out.append(st)
            continue
        is_state = st.lvalue.startswith(f"{STATE_ARG}->")
        raw_names = raw_states if is_state else raw_commands
        expr = st.expr
        if expr.is_symbolic() and expr.name() in lets:      # a command's `U1_limited`
            raw, chain = _clamp_chain(lets[expr.name()], constants)
        else:
            raw, chain = _clamp_chain(expr, constants)
        if not chain:
            out.append(st)
            raw_names.append(st.lvalue.replace(f"{STATE_ARG}->", "next.")
                             .replace(f"{COMMAND_ARG}->", "cmd."))
        elif raw.is_symbolic():
            out.append(st)
            raw_names.append(raw.name())
        else:       # a projection: name the value before it
            sym = ca.SX.sym(f"{element[st.lvalue] if is_state else st.lvalue}_raw")
            rebuilt = sym
            for op, bound in chain:
                rebuilt = ca.fmin(bound, rebuilt) if op == ca.OP_FMIN else ca.fmax(bound, rebuilt)
            out += [Let(sym, raw, "before its projection"), Assign(st.lvalue, rebuilt, st.doc)]
            raw_names.append(sym.name())
    return out, raw_commands + raw_states


def _body(program: Program, printer: Printer, status_prefix: str, guarded: bool,
          all_statements: list | None = None) -> list[dict]:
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
    for k, st in enumerate(statements):
        for v in ca.symvar(st.expr):
            readers.setdefault(v.name(), []).append(k)
    updated_at = {st.lvalue: k for k, st in enumerate(statements) if isinstance(st, Assign)}
    direct, pending = {}, {}
    for a in program.states:
        for i, n in enumerate(a.element_names):
            member = f"{STATE_ARG}->{a.name}[{i}]"
            last_read = max(readers.get(n, [-1]))
            if guarded or last_read <= updated_at.get(member, len(statements)):
                direct[n] = ca.SX.sym(member)
            else:
                pending[n] = member
    state_syms = [s for a in program.states for s in program.state[a.name]]
    olds = [s for s in state_syms if s.name() in direct]
    news = [direct[s.name()] for s in olds]

    def target(lvalue: str) -> str:
        if not guarded:
            return lvalue
        return lvalue.replace(f"{STATE_ARG}->", "next.").replace(f"{COMMAND_ARG}->", "cmd.")

    blocks: list[dict] = [{"title": "", "lines": []}]
    for st in all_statements:
        if isinstance(st, Section):
            blocks.append({"title": st.title, "lines": []})
            continue
        used = {v.name() for v in ca.symvar(st.expr)}
        for n in [n for n in pending if n in used]:
            blocks[-1]["lines"].append(f"const {printer.real} {n} = {pending.pop(n)};")
        expr = ca.substitute([st.expr], olds, news)[0] if olds else st.expr
        if isinstance(st, Flag):
            temps, cond = printer.condition(expr)
            code = f"if ({cond}) status |= {status_prefix}{st.bit};"
            blocks[-1]["lines"] += temps + _with_comment(code, st.doc)
            continue
        lvalue, declare = ((st.sym.name(), True) if isinstance(st, Let)
                           else (target(st.lvalue), False))
        lines = printer.assignments([(lvalue, expr, declare)])
        blocks[-1]["lines"] += lines[:-1] + _with_comment(lines[-1], st.doc)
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


# The C API's identifiers per configuration, and the step function's own locals.
_API_SUFFIXES = ("real", "measurement", "reference", "command", "state", "step", "initialize")
_STEP_LOCALS = ("state", "y", "ref", "u", "status", "inputs", "cmd", "next", "results")


def _check_names(cfg: Config, program: Program, printer: Printer) -> None:
    """Refuse a `name` that makes two identifiers of the generated C the same, such as the
    inline helper `U1_min` of name = "U1" and the command limit `U1_min`."""
    owners: dict[str, str] = {}
    declared = [(f"{cfg.name}_{s}", "the C API") for s in _API_SUFFIXES]
    declared += [(re.search(r"(\w+)\(", h.split("static inline", 1)[1]).group(1),
                  "an inline helper") for h in printer.helpers()]
    declared += [(c.name, "a parameter of the law") for c in program.constants]
    declared += [(st.sym.name(), "a value of the step") for st in program.statements
                 if isinstance(st, Let)]
    declared += [(n, "a local of the step") for n in _STEP_LOCALS]
    for ident, what in declared:
        if ident in owners and owners[ident] != what:
            raise UserError(f"{cfg.source}: name: {cfg.name!r} makes {what} and "
                            f"{owners[ident]} both '{ident}' in the generated C; choose "
                            f"another name")
        owners.setdefault(ident, what)


def _check_float_literals(cfg: Config, program: Program) -> None:
    """With precision = "float", every constant the law computed (a baseline's designed gains,
    not only the configured values, which `config.parse` checks) must be a normal float."""
    if cfg.precision != "float":
        return
    values = [(c.name, c.value) for c in program.constants]
    values += [(f"the initial {a.name}[{i}]", v) for a in program.states
               for i, v in enumerate(a.initial)]
    for what, v in values:
        if v != 0 and not FLT_MIN <= abs(v) <= FLT_MAX:
            raise UserError(f"{cfg.source}: {what} = {v:g} is not a normal float (its magnitude "
                            f"must lie in [{FLT_MIN:.7g}, {FLT_MAX:.7g}]); precision = "
                            f"\"float\" cannot hold this configuration")


def context(cfg: Config, program: Program) -> dict:
    """The plain-data context every template renders from."""
    real = f"{cfg.name}_real"
    printer = Printer(real=real, precision=cfg.precision, helper_prefix=f"{cfg.name}_")
    guarded = cfg.guards.nonfinite
    statements, checked = _unclamped(program) if guarded else (program.statements, [])
    body = _body(program, printer, f"{cfg.name.upper()}_STATUS_", guarded, statements)
    _check_names(cfg, program, printer)
    _check_float_literals(cfg, program)
    updates = [st.lvalue for st in program.statements
               if isinstance(st, Assign) and st.lvalue.startswith(f"{STATE_ARG}->")]
    state_used = guarded or bool(set(program.state_names()) & program.symbols_used()) or updates
    return {
        "name": cfg.name,
        "NAME": cfg.name.upper(),
        "real": real,
        "precision": cfg.precision,
        "law_title": program.title,
        "generator_version": __version__,
        "casadi_version": ca.__version__,
        "config_sha256": cfg.sha256(),
        "sample_time": printer.literal(cfg.sample_time),
        "sample_time_doc": repr(cfg.sample_time),
        "measurement": [(f, FIELD_DOCS[f]) for f in MEASUREMENT_FIELDS],
        "reference": [(f, FIELD_DOCS[f]) for f in REFERENCE_FIELDS],
        "command": [(f, COMMAND_DOCS[f]) for f in COMMAND_FIELDS],
        "states": [{"name": a.name, "size": len(a.element_names), "doc": a.doc,
                    "initial": [printer.literal(v) for v in a.initial]} for a in program.states],
        "constants": [{"name": c.name, "value": printer.literal(c.value), "doc": c.doc}
                      for c in program.constants],
        "state_unused": not state_used,
        "guarded": guarded,
        "zero": printer.literal(0.0),
        "inputs": [f"{MEASUREMENT_ARG}->{f}" for f in MEASUREMENT_FIELDS]
                  + [f"{REFERENCE_ARG}->{f}" for f in REFERENCE_FIELDS],
        "commits": [(lv, lv.replace(f"{STATE_ARG}->", "next.")) for lv in updates],
        "checked": checked,
        "status_bits": [(b, v, d) for b, (v, d) in STATUS_BITS.items()],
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
    env = _environment()
    ctx = context(cfg, program)
    return {pattern.format(name=cfg.name): env.get_template(tpl).render(ctx)
            for tpl, pattern in OUTPUTS}


def write_atomically(files: dict[str, str | bytes], target: Path) -> None:
    """Replace the folder `target` by exactly `files`. At every instant, whatever happens to this
    process (an error, Ctrl-C, SIGKILL) and however many write the same folder at once, `target`
    is either the old complete folder or the new one. See `atomic.replace_folder`."""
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
            out += difflib.unified_diff(old.splitlines(True), files[name].splitlines(True),
                                        f"{path} (on disk)", f"{path} (regenerated)")
    return "".join(out)

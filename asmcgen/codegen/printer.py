"""CasADi SX -> C statements.

This room knows C and CasADi, not quadrotors. It walks the instruction list of an SX function
(`n_instructions`, `instruction_id`, `instruction_input`, `instruction_output`,
`instruction_constant`) after CasADi's common-subexpression elimination, and rebuilds expressions:
a value used once is inlined into its user, a value used more than once becomes a
`const REAL tN = ...;`. Evaluation order is exactly CasADi's: a right operand of the same
precedence keeps its parentheses, since floating-point `a + (b + c)` is not `(a + b) + c`.

Precision is a property of the printer: in float builds literals carry an `f` suffix and math
calls are the `f` variants (`sinf`, `fabsf`), so no value is promoted to double.

min and max are emitted as `static inline` helpers (`PREFIXmin`, `PREFIXmax`) rather than calls
of C's fmin and fmax: without -ffast-math gcc keeps those as library calls, which also force every
live value out of the registers. The helpers equal fmin and fmax on every pair of numbers; a NaN
in the second operand passes through (C's fmin would return the first), so `sat(NaN)` is NaN,
not -1, and reaches the caller's checks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca

# How each operation is spelled and how tightly it binds come from the table that the SIL's
# rounding-error bound reads too.
from .operations import ATOM, MUL, NEEDS_NAMED_OPERAND, NEGATIVE, UNARY, operation


@dataclass
class _Value:
    text: str
    prec: int
    simple: bool = False  # a name or a literal: free to repeat, never worth a temporary
    bare: str | None = None  # a comparison without its conversion to the real type


def _wrap(v: _Value, prec: int, right: bool = False) -> str:
    """`v` as an operand of an operation of precedence `prec`, parenthesized where C would
    otherwise bind it differently. A right operand of equal precedence keeps its parentheses:
    C is left-associative and floating-point arithmetic is not associative."""
    return f"({v.text})" if v.prec < prec or (right and v.prec == prec) else v.text


@dataclass
class Printer:
    """Prints assignments of SX expressions for one C function; temporaries are numbered per
    printer so that several statements of one function never collide."""

    real: str  # the C type name, e.g. "asmc_real"
    precision: str  # "double" | "float"
    helper_prefix: str = ""  # of the emitted helpers: PREFIXsign, PREFIXmin, PREFIXmax
    temp_prefix: str = "t"
    # How free symbols are spelled in C, by symbol name (`y->z` for a measurement field); a
    # symbol not in it is spelled by its name.
    spelling: dict[str, str] = field(default_factory=dict)
    _temps: int = 0
    helpers_used: set[str] = field(default_factory=set)

    # --- literals and names ------------------------------------------------------------------
    def literal(self, x: float) -> str:
        """A C literal of the printer's precision, exact for doubles (shortest round-trip)."""
        if math.isnan(x):
            return f"(({self.real})NAN)"
        if x == math.inf:
            return f"(({self.real})INFINITY)"
        if x == -math.inf:
            return f"(-({self.real})INFINITY)"
        text = repr(float(x))
        if "e" not in text and "." not in text:
            text += ".0"
        return text + ("f" if self.precision == "float" else "")

    def _temp(self) -> str:
        self._temps += 1
        return f"{self.temp_prefix}{self._temps}"

    # --- the walk ----------------------------------------------------------------------------
    def assignments(self, targets: list[tuple[str, ca.SX, bool]]) -> list[str]:
        """C statements computing each (lvalue, expression, declare) in order; `declare` makes
        the target a new `const REAL` local. Free symbols are spelled by `spelling`, else by their
        SX names."""

        def output(i: int, v: _Value, lines: list[str]) -> None:
            lvalue, _, declare = targets[i]
            lines.append(
                f"const {self.real} {lvalue} = {v.text};" if declare else f"{lvalue} = {v.text};"
            )

        return self._walk([e for _, e, _ in targets], output)

    def condition(self, expr: ca.SX) -> tuple[list[str], str]:
        """(statements of its temporaries, the text of `expr` as an `if` condition): a
        comparison is spelled bare, without its conversion to the real type."""
        found: list[_Value] = []
        lines = self._walk([expr], lambda i, v, lines: found.append(v))
        (v,) = found
        return lines, v.bare or v.text

    def _walk(self, outputs: list[ca.SX], output) -> list[str]:
        exprs = [ca.SX(e) for e in outputs]
        syms = ca.symvar(ca.vertcat(*exprs))
        fn = ca.Function("stmt", syms, exprs, {"cse": True})
        names = [s.name() for s in syms]
        n = fn.n_instructions()
        ops = [
            (fn.instruction_id(k), fn.instruction_input(k), fn.instruction_output(k))
            for k in range(n)
        ]

        # Pass 1: single static assignment over CasADi's reused work registers, and use counts.
        reg: dict[int, int] = {}
        args: list[list[int]] = []
        uses = [0] * n
        for k, (op, ins, outs) in enumerate(ops):
            if op == ca.OP_INPUT:
                args.append([])
            else:
                args.append([reg[i] for i in ins if i >= 0])
                for a in args[-1]:
                    uses[a] += 1
            if op != ca.OP_OUTPUT:
                reg[outs[0]] = k

        # Pass 2: rebuild expressions, naming what is used more than once.
        lines: list[str] = []
        vals: dict[int, _Value] = {}
        for k, (op, ins, outs) in enumerate(ops):
            if op == ca.OP_OUTPUT:
                (result,) = args[k]
                output(outs[0], vals[result], lines)
                continue
            if op == ca.OP_INPUT:
                v = _Value(self.spelling.get(names[ins[0]], names[ins[0]]), ATOM, simple=True)
            elif op == ca.OP_CONST:
                # A literal spelled with a minus sign is parenthesized as an operand of +, -, *
                # and /: `a + (-2.5)`, not `a + -2.5` (see NEGATIVE).
                text = self.literal(fn.instruction_constant(k))
                v = _Value(text, NEGATIVE if text.startswith("-") else ATOM, simple=True)
            else:
                operands = [vals[a] for a in args[k]]
                if op in NEEDS_NAMED_OPERAND:
                    operands = [self._named(x, lines) for x in operands]
                v = self._expr(op, operands)
            if uses[k] > 1:
                v = self._named(v, lines)
            vals[k] = v
        return lines

    def _named(self, v: _Value, lines: list[str]) -> _Value:
        """`v` as a name, free to repeat: itself if it is a name or a literal, else a new
        temporary holding it."""
        if v.simple:
            return v
        t = self._temp()
        lines.append(f"const {self.real} {t} = {v.text};")
        return _Value(t, ATOM, simple=True)

    def _expr(self, op: int, operands: list[_Value]) -> _Value:
        o = operation(op)
        form, name, prec = o.form, o.c_name(self.precision), o.precedence
        if form == "helper":
            self.helpers_used.add(name)
            name = self.helper_prefix + name
        if form in ("call", "helper"):
            return _Value(f"{name}({', '.join(v.text for v in operands)})", ATOM)
        if len(operands) == 1:
            return self._unary(op, form, name, *operands)
        return self._binary(form, name, prec, *operands)

    def _unary(self, op: int, form: str, name: str, x: _Value) -> _Value:
        if form == "prefix":
            if op == ca.OP_NOT:
                return _Value(f"({self.real}){name}{_wrap(x, UNARY)}", UNARY)
            # a minus of a conversion keeps it in parentheses: `-((r)!a)`, not `-(r)!a`
            return _Value(f"{name}{_wrap(x, UNARY, True)}", UNARY)
        if form == "identity":
            return x
        if form == "square":
            return _Value(f"{x.text}*{x.text}", MUL)
        if form == "twice":
            return _Value(f"{self.literal(2.0)}*{_wrap(x, MUL, True)}", MUL)
        if form == "inverse":
            return _Value(f"{self.literal(1.0)}/{_wrap(x, MUL, True)}", MUL)
        raise NotImplementedError(f"operation form {form!r} has no printer")

    def _binary(self, form: str, name: str, prec: int, x: _Value, y: _Value) -> _Value:
        if form == "infix":
            # products and quotients bind tighter than sums: written without spaces
            space = "" if prec == MUL else " "
            return _Value(f"{_wrap(x, prec)}{space}{name}{space}{_wrap(y, prec, True)}", prec)
        if form == "compare":
            # Neither operand is itself a comparison: those are converted to the real type,
            # `(r)(a < b)`, which binds like a unary operator.
            bare = f"{_wrap(x, prec)} {name} {_wrap(y, prec)}"
            return _Value(f"({self.real})({bare})", UNARY, bare=bare)
        if form == "select":
            # `?:` binds loosest of all: its condition needs no parentheses
            return _Value(f"({x.text} ? {y.text} : {self.literal(0.0)})", ATOM)
        raise NotImplementedError(f"operation form {form!r} has no printer")

    def helpers(self) -> list[str]:
        """Definitions of the helper functions the printed statements call."""
        out = []
        r, pre = self.real, self.helper_prefix
        if "sign" in self.helpers_used:
            zero = self.literal(0.0)
            one = self.literal(1.0)
            out.append(
                f"/* sgn(x) with sgn(0) = 0; NaN passes through. */\n"
                f"static inline {r} {pre}sign({r} x)\n"
                f"{{\n    return x > {zero} ? {one} : (x < {zero} ? -{one} : x);\n}}"
            )
        for name, cmp in (("min", "<"), ("max", ">")):
            if name in self.helpers_used:
                out.append(
                    f"/* f{name}(a, b) inlined; a NaN in b passes through. */\n"
                    f"static inline {r} {pre}{name}({r} a, {r} b)\n"
                    f"{{\n    return a {cmp} b ? a : b;\n}}"
                )
        return out


# A long statement is broken before a binary operator or after a comma, never inside a name,
# a literal or a call's name, so every piece still reads as C.
_BREAK_BEFORE = frozenset(
    ("+", "-", "*", "/", "<", "<=", ">", ">=", "==", "!=", "&&", "||", "?", ":")
)


def wrap(code: str, width: int, indent: str = "    ") -> list[str]:
    """`code` as lines of at most `width` characters where it can be broken: continuation
    lines are indented by `indent` and start with the operator they continue with."""
    tokens = code.split(" ")
    chunks = [tokens[0]]
    for prev, tok in zip(tokens, tokens[1:]):
        if tok in _BREAK_BEFORE or prev.endswith(","):
            chunks.append(tok)
        else:
            chunks[-1] += " " + tok
    lines = [chunks[0]]
    for chunk in chunks[1:]:
        if len(lines[-1]) + 1 + len(chunk) <= width:
            lines[-1] += " " + chunk
        else:
            lines.append(indent + chunk)
    return lines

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

# C precedence levels, higher binds tighter. Only their order matters (a mutant that moves one
# without passing another prints the same C).
_ATOM, _UNARY, _MUL, _ADD, _REL, _EQ, _AND, _OR, _COND = 100, 90, 80, 70, 60, 55, 40, 35, 20

_BINARY = {
    ca.OP_ADD: ("+", _ADD), ca.OP_SUB: ("-", _ADD), ca.OP_MUL: ("*", _MUL),
    ca.OP_DIV: ("/", _MUL),
}
_COMPARE = {
    ca.OP_LT: ("<", _REL), ca.OP_LE: ("<=", _REL), ca.OP_EQ: ("==", _EQ),
    ca.OP_NE: ("!=", _EQ), ca.OP_AND: ("&&", _AND), ca.OP_OR: ("||", _OR),
}
_MATH1 = {
    ca.OP_SIN: "sin", ca.OP_COS: "cos", ca.OP_TAN: "tan", ca.OP_ASIN: "asin",
    ca.OP_ACOS: "acos", ca.OP_ATAN: "atan", ca.OP_EXP: "exp", ca.OP_LOG: "log",
    ca.OP_SQRT: "sqrt", ca.OP_FABS: "fabs", ca.OP_FLOOR: "floor", ca.OP_CEIL: "ceil",
    ca.OP_TANH: "tanh", ca.OP_SINH: "sinh", ca.OP_COSH: "cosh", ca.OP_ASINH: "asinh",
    ca.OP_ACOSH: "acosh", ca.OP_ATANH: "atanh", ca.OP_ERF: "erf", ca.OP_LOG1P: "log1p",
    ca.OP_EXPM1: "expm1",
}
_MATH2 = {
    ca.OP_POW: "pow", ca.OP_CONSTPOW: "pow", ca.OP_ATAN2: "atan2", ca.OP_FMOD: "fmod",
    ca.OP_COPYSIGN: "copysign", ca.OP_HYPOT: "hypot",
}
_HELPER2 = {ca.OP_FMIN: "min", ca.OP_FMAX: "max"}
# Operations whose operand is referred to twice in the emitted C: it must be a name, not an
# expression, or the work would be done twice.
_NEEDS_NAMED_OPERAND = (ca.OP_SQ,)


@dataclass
class _Value:
    text: str
    prec: int
    simple: bool = False   # a name or a literal: free to repeat, never worth a temporary
    bare: str | None = None  # a comparison without its conversion to the real type


@dataclass
class Printer:
    """Prints assignments of SX expressions for one C function; temporaries are numbered per
    printer so that several statements of one function never collide."""

    real: str                      # the C type name, e.g. "asmc_real"
    precision: str                 # "double" | "float"
    helper_prefix: str = ""        # of the emitted helpers: PREFIXsign, PREFIXmin, PREFIXmax
    temp_prefix: str = "t"
    _temps: int = 0
    helpers_used: set[str] = field(default_factory=set)

    # --- literals and names ------------------------------------------------------------------
    def literal(self, x: float) -> str:
        """A C literal of the printer's precision, exact for doubles (shortest round-trip)."""
        if math.isnan(x):
            return f"(({self.real})NAN)"
        if math.isinf(x):
            return f"(({self.real})INFINITY)" if x > 0 else f"(-({self.real})INFINITY)"
        text = repr(float(x))
        if "e" not in text and "." not in text:
            text += ".0"
        return text + ("f" if self.precision == "float" else "")

    def math(self, fn: str) -> str:
        return fn + "f" if self.precision == "float" else fn

    def _temp(self) -> str:
        self._temps += 1
        return f"{self.temp_prefix}{self._temps}"

    # --- the walk ----------------------------------------------------------------------------
    def assignments(self, targets: list[tuple[str, ca.SX, bool]]) -> list[str]:
        """C statements computing each (lvalue, expression, declare) in order; `declare` makes
        the target a new `const REAL` local. Free symbols are spelled by their SX names."""
        def output(i: int, v: _Value, lines: list[str]) -> None:
            lvalue, _, declare = targets[i]
            lines.append(f"const {self.real} {lvalue} = {v.text};" if declare
                         else f"{lvalue} = {v.text};")
        return self._walk([e for _, e, _ in targets], output)

    def condition(self, expr: ca.SX) -> tuple[list[str], str]:
        """(statements of its temporaries, the text of `expr` as an `if` condition): a
        comparison is spelled bare, without its conversion to the real type."""
        found: list[_Value] = []
        lines = self._walk([expr], lambda i, v, lines: found.append(v))
        return lines, found[0].bare or found[0].text

    def _walk(self, outputs: list[ca.SX], output) -> list[str]:
        exprs = [ca.SX(e) for e in outputs]
        syms = ca.symvar(ca.vertcat(*exprs))
        fn = ca.Function("stmt", syms, exprs, {"cse": True})
        names = [s.name() for s in syms]
        n = fn.n_instructions()
        ops = [(fn.instruction_id(k), fn.instruction_input(k), fn.instruction_output(k))
               for k in range(n)]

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
                output(outs[0], vals[args[k][0]], lines)
                continue
            if op == ca.OP_INPUT:
                v = _Value(names[ins[0]], _ATOM, simple=True)
            elif op == ca.OP_CONST:
                x = fn.instruction_constant(k)
                # A negative literal binds like a sum, so it is parenthesized as an operand of
                # +, -, * and /: `a + (-2.5)`, not `a + -2.5`. Only readability: any precedence
                # between _ADD and _MUL (a mutant's `_ADD + 1`) computes the same, since C
                # parses `a - -2.5` as `a - (-2.5)` and the products still get parentheses.
                v = _Value(self.literal(x), _ADD - 1 if x < 0 else _ATOM, simple=True)
            else:
                operands = [vals[a] for a in args[k]]
                if op in _NEEDS_NAMED_OPERAND and not operands[0].simple:
                    operands = [self._name(operands[0], lines)]
                v = self._expr(op, operands)
            if uses[k] > 1 and not v.simple:
                v = self._name(v, lines)
            vals[k] = v
        return lines

    def _name(self, v: _Value, lines: list[str]) -> _Value:
        t = self._temp()
        lines.append(f"const {self.real} {t} = {v.text};")
        return _Value(t, _ATOM, simple=True)

    def _expr(self, op: int, a: list[_Value]) -> _Value:
        def wrap(v: _Value, prec: int, right: bool = False) -> str:
            # A right operand of equal precedence keeps its parentheses: C is left-associative
            # and floating-point arithmetic is not associative.
            return f"({v.text})" if v.prec < prec or (right and v.prec == prec) else v.text

        real = self.real
        if op in _BINARY:
            sym, prec = _BINARY[op]
            return _Value(f"{wrap(a[0], prec)}{sym}{wrap(a[1], prec, True)}"
                          if prec == _MUL else
                          f"{wrap(a[0], prec)} {sym} {wrap(a[1], prec, True)}", prec)
        if op == ca.OP_NEG:
            return _Value(f"-{wrap(a[0], _UNARY, True)}", _UNARY)
        if op == ca.OP_ASSIGN:
            return a[0]
        if op == ca.OP_SQ:
            return _Value(f"{a[0].text}*{a[0].text}", _MUL)
        if op == ca.OP_TWICE:
            return _Value(f"{self.literal(2.0)}*{wrap(a[0], _MUL, True)}", _MUL)
        if op == ca.OP_INV:
            return _Value(f"{self.literal(1.0)}/{wrap(a[0], _MUL, True)}", _MUL)
        if op in _MATH1:
            return _Value(f"{self.math(_MATH1[op])}({a[0].text})", _ATOM)
        if op in _MATH2:
            return _Value(f"{self.math(_MATH2[op])}({a[0].text}, {a[1].text})", _ATOM)
        if op == ca.OP_SIGN:
            self.helpers_used.add("sign")
            return _Value(f"{self.helper_prefix}sign({a[0].text})", _ATOM)
        if op in _HELPER2:
            self.helpers_used.add(_HELPER2[op])
            return _Value(f"{self.helper_prefix}{_HELPER2[op]}({a[0].text}, {a[1].text})", _ATOM)
        if op in _COMPARE:
            sym, prec = _COMPARE[op]
            bare = f"{wrap(a[0], prec)} {sym} {wrap(a[1], prec, True)}"
            return _Value(f"({real})({bare})", _UNARY, bare=bare)
        if op == ca.OP_NOT:
            return _Value(f"({real})!{wrap(a[0], _UNARY)}", _UNARY)
        if op == ca.OP_IF_ELSE_ZERO:
            return _Value(f"({wrap(a[0], _OR)} ? {a[1].text} : {self.literal(0.0)})", _ATOM)
        raise NotImplementedError(f"CasADi operation {op} has no C spelling in this printer")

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
                f"{{\n    return x > {zero} ? {one} : (x < {zero} ? -{one} : x);\n}}")
        for name, cmp in (("min", "<"), ("max", ">")):
            if name in self.helpers_used:
                out.append(
                    f"/* f{name}(a, b) inlined; a NaN in b passes through. */\n"
                    f"static inline {r} {pre}{name}({r} a, {r} b)\n"
                    f"{{\n    return a {cmp} b ? a : b;\n}}")
        return out

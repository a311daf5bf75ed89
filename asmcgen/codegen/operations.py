"""The one table of CasADi SX operations: how each is spelled in C per precision, how tightly it
binds, and how its rounding error propagates.

Two readers, one table: the printer (`codegen.printer`) spells every operation from here, and the
float check of the software-in-the-loop (`sil.magnitude_function`) bounds its rounding error with
the rule from here. An operation is printable exactly when it has a rounding rule, so a law
using, say, `ca.exp` or `ca.tan` both prints and passes the float check.

A rounding rule maps (x, M(x), y, M(y), tol) to (value, M(value), conditioned): M is the
magnitude of the terms a value is made of, the quantity a float evaluation errs by a few ulps of
(see `sil.magnitude_function`); `conditioned` is 0 where the operation jumps within `tol`
relative rounding of its operands (a comparison at equality, sgn at 0), where no tolerance can
hold, and 1 elsewhere.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca

# C precedence levels, loosest first (a higher level binds tighter): only their order means
# anything. NEGATIVE is a negative literal's: C reads `-2.5` as unary minus on 2.5, but the
# printer parenthesizes it as an operand of + - * / (`a + (-2.5)`, never `a + -2.5`) and leaves
# it bare in a comparison (`a < -2.5`), so it sits between a sum and a comparison.
OR, AND, EQ, REL, NEGATIVE, ADD, MUL, UNARY, ATOM = range(9)

SX = ca.SX
# (x, M(x), y, M(y), tol) -> (value, M(value), conditioned); y and M(y) are None for unary ops.
Rule = Callable[[SX, SX, "SX | None", "SX | None", float], tuple[SX, SX, SX]]


@dataclass(frozen=True)
class Operation:
    """One SX operation. `form` says how the printer writes it:
    infix `a OP b`; compare `(real)(a OP b)`; prefix `OP a`; call `fn(a)` or `fn(a, b)`, with
    `float_name` in float builds; helper `PREFIXname(...)`, a static inline of the printer;
    square `a*a`; twice `2*a`; inverse `1/a`; select `(c ? a : 0)`; identity (a copy)."""

    op: int
    name: str  # the C operator or the double-precision function name
    form: str
    precedence: int
    arity: int
    rounding: Rule

    def c_name(self, precision: str) -> str:
        """The spelling in C: the `f` variant of a math function in float builds."""
        if self.form == "call" and precision == "float":
            return self.name + "f"
        return self.name


# --- rounding rules ---------------------------------------------------------------------------
_ONE = ca.SX(1)


def _away(x: SX, mx: SX, tol: float) -> SX:
    """1 where the truth of `x != 0` survives rounding: x exact (no terms) or clear of zero."""
    return ca.logic_or(mx == 0, ca.fabs(x) > tol * mx)


def _sum(x, mx, y, my, tol):
    return x + y, mx + my, _ONE


def _difference(x, mx, y, my, tol):
    return x - y, mx + my, _ONE


def _product(x, mx, y, my, tol):
    return x * y, ca.fabs(y) * mx + ca.fabs(x) * my, _ONE


def _quotient(x, mx, y, my, tol):
    v = x / y
    return v, mx / ca.fabs(y) + ca.fabs(v) * my / ca.fabs(y), _ONE


def _exact(fn: Callable[..., SX]) -> Rule:
    """An operation that rounds nothing: its result has the terms of its (first) operand."""
    return lambda x, mx, y, my, tol: (fn(x) if y is None else fn(x, y), mx, _ONE)


def _smooth(fn: Callable[[SX], SX]) -> Rule:
    """A differentiable function: the first-order propagation of its argument's error,
    |f'(x)| M(x), and at least its own rounding, |f(x)|."""
    t = ca.SX.sym("t")
    derivative = ca.Function("df", [t], [ca.jacobian(fn(t), t)])

    def rule(x, mx, y, my, tol):
        v = fn(x)
        return v, ca.fmax(ca.fabs(derivative(x)) * mx, ca.fabs(v)), _ONE

    return rule


def _smooth2(
    fn: Callable[[SX, SX], SX],
    dx: Callable[[SX, SX, SX], SX],
    dy: Callable[[SX, SX, SX], SX] | None,
) -> Rule:
    """A differentiable function of two arguments, |df/dx| M(x) + |df/dy| M(y) and at least
    |f|; `dy` None: the second argument is a constant of the program."""

    def rule(x, mx, y, my, tol):
        v = fn(x, y)
        m = ca.fabs(dx(x, y, v)) * mx + (ca.fabs(dy(x, y, v)) * my if dy is not None else 0)
        return v, ca.fmax(m, ca.fabs(v)), _ONE

    return rule


def _square(x, mx, y, my, tol):
    return x * x, 2 * ca.fabs(x) * mx, _ONE


def _twice(x, mx, y, my, tol):
    return 2 * x, 2 * mx, _ONE


def _extreme(fn):
    return lambda x, mx, y, my, tol: (fn(x, y), ca.fmax(mx, my), _ONE)


def _compare(fn):
    """Exact, but a jump where the operands are within rounding of each other (a dead zone's
    edge)."""
    return lambda x, mx, y, my, tol: (fn(x, y), ca.SX(0), ca.fabs(x - y) > tol * (mx + my))


def _sign(x, mx, y, my, tol):
    return ca.sign(x), ca.SX(0), ca.fabs(x) > tol * mx


def _step(fn):
    """floor and ceil: exact, with a jump at every integer."""
    return lambda x, mx, y, my, tol: (fn(x), ca.SX(0), ca.fabs(x - ca.floor(x + 0.5)) > tol * mx)


def _logic(fn):
    def rule(x, mx, y, my, tol):
        if y is None:
            return fn(x), ca.SX(0), _away(x, mx, tol)
        return fn(x, y), ca.SX(0), _away(x, mx, tol) * _away(y, my, tol)

    return rule


def _select(x, mx, y, my, tol):
    select = ca.OP_IF_ELSE_ZERO
    return ca.SX.binary(select, x, y), ca.SX.binary(select, x, my), _away(x, mx, tol)


def _fmod(x, mx, y, my, tol):
    # fmod(a, b) = a - trunc(a/b) b: where a/b crosses a non-zero integer it jumps by |b|,
    # between a remainder near 0 and one near |b|. The remainder moves with a and b by up to
    # tol (M(a) + |q| M(b)), and |b| itself by tol M(b).
    v = ca.fmod(x, y)
    q = (x - v) / y
    m = mx + ca.fabs(q) * my
    # mutation: equivalent (comparison): at |v| equal to its reach the remainder can only come
    # down to 0 exactly, where fmod is continuous (its jump is from |b| to 0), so > and >= are
    # both sound there, > being the more cautious.
    clear_of_zero = ca.fabs(v) > tol * m
    clear_of_b = ca.fabs(y) - ca.fabs(v) > tol * (m + my)
    return v, m, clear_of_zero * clear_of_b


def _row(op: int, name: str, form: str, precedence: int, arity: int, rule: Rule) -> Operation:
    return Operation(op, name, form, precedence, arity, rule)


_MATH1 = {
    ca.OP_SIN: ("sin", ca.sin),
    ca.OP_COS: ("cos", ca.cos),
    ca.OP_TAN: ("tan", ca.tan),
    ca.OP_ASIN: ("asin", ca.asin),
    ca.OP_ACOS: ("acos", ca.acos),
    ca.OP_ATAN: ("atan", ca.atan),
    ca.OP_EXP: ("exp", ca.exp),
    ca.OP_LOG: ("log", ca.log),
    ca.OP_SQRT: ("sqrt", ca.sqrt),
    ca.OP_TANH: ("tanh", ca.tanh),
    ca.OP_SINH: ("sinh", ca.sinh),
    ca.OP_COSH: ("cosh", ca.cosh),
    ca.OP_ASINH: ("asinh", ca.asinh),
    ca.OP_ACOSH: ("acosh", ca.acosh),
    ca.OP_ATANH: ("atanh", ca.atanh),
    ca.OP_ERF: ("erf", ca.erf),
    ca.OP_LOG1P: ("log1p", ca.log1p),
    ca.OP_EXPM1: ("expm1", ca.expm1),
}

OPERATIONS: dict[int, Operation] = {
    o.op: o
    for o in [
        _row(ca.OP_ADD, "+", "infix", ADD, 2, _sum),
        _row(ca.OP_SUB, "-", "infix", ADD, 2, _difference),
        _row(ca.OP_MUL, "*", "infix", MUL, 2, _product),
        _row(ca.OP_DIV, "/", "infix", MUL, 2, _quotient),
        _row(ca.OP_NEG, "-", "prefix", UNARY, 1, _exact(lambda x: -x)),
        _row(ca.OP_NOT, "!", "prefix", UNARY, 1, _logic(ca.logic_not)),
        _row(ca.OP_ASSIGN, "", "identity", ATOM, 1, _exact(lambda x: x)),
        _row(ca.OP_SQ, "*", "square", MUL, 1, _square),
        _row(ca.OP_TWICE, "*", "twice", MUL, 1, _twice),
        _row(ca.OP_INV, "/", "inverse", MUL, 1, _smooth(lambda x: 1 / x)),
        _row(ca.OP_FABS, "fabs", "call", ATOM, 1, _exact(ca.fabs)),
        _row(ca.OP_FLOOR, "floor", "call", ATOM, 1, _step(ca.floor)),
        _row(ca.OP_CEIL, "ceil", "call", ATOM, 1, _step(ca.ceil)),
        *[_row(op, name, "call", ATOM, 1, _smooth(fn)) for op, (name, fn) in _MATH1.items()],
        _row(
            ca.OP_POW,
            "pow",
            "call",
            ATOM,
            2,
            _smooth2(ca.power, lambda x, y, v: y * v / x, lambda x, y, v: v * ca.log(ca.fabs(x))),
        ),
        # x^c, c a constant of the program: only x carries rounding
        _row(
            ca.OP_CONSTPOW,
            "pow",
            "call",
            ATOM,
            2,
            _smooth2(ca.constpow, lambda x, y, v: y * v / x, None),
        ),
        _row(
            ca.OP_ATAN2,
            "atan2",
            "call",
            ATOM,
            2,
            _smooth2(
                ca.atan2, lambda a, b, v: b / (a * a + b * b), lambda a, b, v: a / (a * a + b * b)
            ),
        ),
        _row(
            ca.OP_HYPOT,
            "hypot",
            "call",
            ATOM,
            2,
            _smooth2(ca.hypot, lambda a, b, v: a / v, lambda a, b, v: b / v),
        ),
        _row(ca.OP_FMOD, "fmod", "call", ATOM, 2, _fmod),
        _row(ca.OP_COPYSIGN, "copysign", "call", ATOM, 2, _exact(ca.copysign)),
        _row(ca.OP_SIGN, "sign", "helper", ATOM, 1, _sign),
        _row(ca.OP_FMIN, "min", "helper", ATOM, 2, _extreme(ca.fmin)),
        _row(ca.OP_FMAX, "max", "helper", ATOM, 2, _extreme(ca.fmax)),
        _row(ca.OP_LT, "<", "compare", REL, 2, _compare(lambda x, y: x < y)),
        _row(ca.OP_LE, "<=", "compare", REL, 2, _compare(lambda x, y: x <= y)),
        _row(ca.OP_EQ, "==", "compare", EQ, 2, _compare(lambda x, y: x == y)),
        _row(ca.OP_NE, "!=", "compare", EQ, 2, _compare(lambda x, y: x != y)),
        _row(ca.OP_AND, "&&", "compare", AND, 2, _logic(ca.logic_and)),
        _row(ca.OP_OR, "||", "compare", OR, 2, _logic(ca.logic_or)),
        _row(ca.OP_IF_ELSE_ZERO, "?:", "select", ATOM, 2, _select),
    ]
}

# Operations whose operand is referred to twice in the emitted C: it must be a name, not an
# expression, or the work would be done twice.
NEEDS_NAMED_OPERAND = frozenset(op for op, o in OPERATIONS.items() if o.form == "square")


def operation(op: int) -> Operation:
    try:
        return OPERATIONS[op]
    except KeyError:
        raise NotImplementedError(
            f"CasADi operation {op} has no entry in the operation table "
            f"(codegen/operations.py): no C spelling, no rounding rule"
        ) from None

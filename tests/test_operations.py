"""The one table of operations: everything the printer can spell has a rounding rule and vice
versa, and a law using math beyond the paper's (exp, tan, atan2, ...) prints, compiles, and passes
both per-step checks of the software-in-the-loop."""

import casadi as ca
import numpy as np
import pytest

from asmcgen.build import CController
from asmcgen.codegen.operations import OPERATIONS
from asmcgen.codegen.printer import Printer
from asmcgen.codegen.render import render, write_atomically
from asmcgen.laws.base import Program, StateArray
from asmcgen.sil import DOUBLE_REL_TOL, FLOAT_ULP_TOL, magnitude_function, step_agreement

from conftest import make_config

# Every elementwise operation CasADi has, whether or not the table knows it.
ELEMENTWISE_UNARY = (
    "NEG",
    "NOT",
    "ASSIGN",
    "SQ",
    "TWICE",
    "INV",
    "FABS",
    "FLOOR",
    "CEIL",
    "SIN",
    "COS",
    "TAN",
    "ASIN",
    "ACOS",
    "ATAN",
    "EXP",
    "LOG",
    "SQRT",
    "TANH",
    "SINH",
    "COSH",
    "ASINH",
    "ACOSH",
    "ATANH",
    "ERF",
    "ERFINV",
    "LOG1P",
    "EXPM1",
    "SIGN",
)
ELEMENTWISE_BINARY = (
    "ADD",
    "SUB",
    "MUL",
    "DIV",
    "POW",
    "CONSTPOW",
    "ATAN2",
    "HYPOT",
    "FMOD",
    "REMAINDER",
    "COPYSIGN",
    "FMIN",
    "FMAX",
    "LT",
    "LE",
    "EQ",
    "NE",
    "AND",
    "OR",
    "IF_ELSE_ZERO",
)


def _expression(name: str) -> tuple[ca.SX, list[ca.SX], int]:
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    op = getattr(ca, f"OP_{name}")
    if name in ELEMENTWISE_UNARY:
        return ca.SX.unary(op, a), [a], op
    if name == "CONSTPOW":  # a power by a constant that CasADi does not turn into products
        return ca.SX.binary(op, a, ca.SX(1.7)), [a], op
    return ca.SX.binary(op, a, b), [a, b], op


def _ops_in(expr: ca.SX, syms: list[ca.SX]) -> set[int]:
    f = ca.Function("f", syms, [expr])
    return {f.instruction_id(k) for k in range(f.n_instructions())}


def _prints(expr: ca.SX) -> bool:
    try:
        Printer(real="double", precision="double").assignments([("out", expr, True)])
    except NotImplementedError:
        return False
    return True


def _has_rounding_rule(expr: ca.SX, syms: list[ca.SX]) -> bool:
    try:
        magnitude_function(ca.Function("f", syms, [expr]))
    except NotImplementedError:
        return False
    return True


@pytest.mark.parametrize("name", ELEMENTWISE_UNARY + ELEMENTWISE_BINARY)
def test_an_operation_prints_exactly_when_it_has_a_rounding_rule(name):
    expr, syms, op = _expression(name)
    if op not in _ops_in(expr, syms) and op != ca.OP_ASSIGN:
        pytest.skip(f"CasADi simplifies {name} away when built alone")
    assert _prints(expr) == _has_rounding_rule(expr, syms) == (op in OPERATIONS)


def test_the_table_covers_every_operation_the_paper_laws_need_and_more():
    names = {n for n in dir(ca) if n.startswith("OP_")}
    covered = {n for n in names if getattr(ca, n) in OPERATIONS}
    assert {
        "OP_EXP",
        "OP_TAN",
        "OP_ATAN2",
        "OP_SQRT",
        "OP_POW",
        "OP_TWICE",
        "OP_INV",
        "OP_AND",
        "OP_IF_ELSE_ZERO",
    } <= covered
    # float builds call the f variants of libm, never a double function
    assert OPERATIONS[ca.OP_EXP].c_name("float") == "expf"
    assert OPERATIONS[ca.OP_FMIN].c_name("float") == "min"  # a helper of the printer


def _exotic_program() -> Program:
    """A made-up law whose every line uses operations the paper's laws do not."""
    prog = Program(
        "operations beyond the paper's",
        [StateArray("q", ("q1", "q2"), (0.5, -0.25), "two made-up states")],
    )
    y, ref, q = prog.y, prog.ref, prog.state["q"]
    gain = prog.constant("gain", 0.75, "a made-up gain")
    e = prog.let("e", ref["z"] - y["z"], "error")
    prog.command("U1", gain * ca.exp(0.1 * e) + ca.tan(0.5 * y["phi"]))
    prog.command("U2", ca.atan2(y["theta"], 1 + y["dz"] ** 2) * ca.sqrt(1 + y["psi"] ** 2))
    prog.command("U3", ca.log(1 + y["dphi"] ** 2) - ca.hypot(q[0], y["dtheta"]) / (2 + q[1] ** 2))
    prog.command(
        "U4",
        ca.sinh(0.2 * e) * ca.cosh(0.1 * y["dpsi"])
        + ca.asinh(q[1])
        + ca.erf(e)
        + ca.if_else(e > 0, ca.expm1(0.01 * e), ca.log1p(0.01 * e * e)),
    )
    prog.update("q", 0, q[0] + 0.01 * ca.atan(e) * ca.power(1.5 + ca.sin(q[1]), 1.3))
    prog.update("q", 1, q[1] - 0.01 * ca.tanh(e) * ca.acos(0.5 * ca.cos(q[0])))
    return prog


@pytest.mark.parametrize("precision", ["double", "float"])
def test_a_law_with_exp_and_tan_prints_and_passes_the_sil_step_check(tmp_path, precision):
    cfg = make_config(name="ops", precision=precision)
    program = _exotic_program()
    files = render(cfg, program)
    assert "exp" in files["ops.c"] and "tan" in files["ops.c"]
    write_atomically(files, tmp_path / "ops")
    c = CController(tmp_path / "ops", "ops", tmp_path / "build")
    a = step_agreement(program, c, n=3000, seed=7)
    if precision == "double":
        assert a.passed and a.max_rel_error <= DOUBLE_REL_TOL, a
    else:
        assert a.passed and a.max_ulps <= FLOAT_ULP_TOL, a
        assert a.max_ulps > 0  # float really rounded: the bound was exercised


def test_the_float_bound_of_exp_and_tan_catches_a_wrong_constant(tmp_path):
    """The rules are not so loose that anything passes: the same law with its gain off by
    1e-5 relative fails the float check against the right reference."""
    cfg = make_config(name="ops", precision="float")
    program = _exotic_program()
    wrong = _exotic_program()
    wrong.constants[0] = type(wrong.constants[0])(
        wrong.constants[0].sym, 0.75 * (1 + 1e-5), wrong.constants[0].doc
    )
    write_atomically(render(cfg, wrong), tmp_path / "ops")
    c = CController(tmp_path / "ops", "ops", tmp_path / "build")
    a = step_agreement(program, c, n=3000, seed=7)
    assert not a.passed and a.worst_output == "u.U1", a
    assert np.isfinite(a.max_ulps)


@pytest.mark.parametrize("name", ELEMENTWISE_UNARY + ELEMENTWISE_BINARY)
def test_the_table_gives_every_operation_the_operands_casadi_gives_it(name):
    expr, syms, op = _expression(name)
    f = ca.Function("f", syms, [expr])
    operands = [
        f.instruction_input(k) for k in range(f.n_instructions()) if f.instruction_id(k) == op
    ]
    if op not in OPERATIONS or not operands:
        pytest.skip(f"{name} is not in the table or CasADi simplifies it away when built alone")
    assert OPERATIONS[op].arity == len(operands[0])


def _magnitude_at(expr: ca.SX, a: ca.SX, value: float) -> float:
    m, conditioned = magnitude_function(ca.Function("f", [a], [expr]))(value)
    assert float(conditioned) == 1.0
    return float(m)


def _derivative(fn, x: float, h: float = 1e-6) -> float:
    return (fn(x + h) - fn(x - h)) / (2 * h)  # central difference: independent of CasADi


def test_the_magnitude_through_a_negation_keeps_its_sign_for_what_follows():
    """exp(-a) at a = 4: the first-order error |exp'(-a)| M(a) = e^-4 * 4 (M(a) = |a|), and at
    least |exp(-a)| itself; the negated value, not a, is what exp sees."""
    a = ca.SX.sym("a")
    fn = lambda x: np.exp(-x)  # noqa: E731
    expected = max(abs(_derivative(fn, 4.0)) * 4.0, fn(4.0))
    assert _magnitude_at(ca.exp(-a), a, 4.0) == pytest.approx(expected, rel=1e-6)


def test_the_magnitude_of_a_power_by_a_constant_is_its_first_order_error():
    """a^1.7 at a = 3: |d(a^1.7)/da| M(a) = 1.7 * 3^0.7 * 3, which exceeds |3^1.7|."""
    a = ca.SX.sym("a")
    power = ca.SX.binary(ca.OP_CONSTPOW, a, ca.SX(1.7))
    fn = lambda x: x**1.7  # noqa: E731
    expected = max(abs(_derivative(fn, 3.0)) * 3.0, fn(3.0))
    assert _magnitude_at(power, a, 3.0) == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("op, fn", [(ca.OP_FLOOR, np.floor), (ca.OP_CEIL, np.ceil)])
def test_floor_and_ceil_are_trusted_only_where_rounding_cannot_move_them(op, fn):
    """An operand x with terms of magnitude M(x) may be off by tol M(x): wherever floor (or ceil)
    takes another value at either end of [x - tol M(x), x + tol M(x)], including an end exactly
    on an integer (floor(1.75 + 0.25) = 2, ceil(2.25 - 0.25) = 2), the rule must say
    `conditioned` 0; where it keeps its value over twice that reach, 1. Exact binary fractions:
    every end of every interval is computed without rounding."""
    rule = OPERATIONS[op].rounding
    tol = 0.25
    checked = {0: 0, 1: 0}
    for x in np.arange(-3.0, 3.0 + 1e-9, 0.125):
        for mx in (0.5, 1.0, 2.0):
            r = tol * mx
            value, m, conditioned = (
                float(ca.evalf(v)) for v in rule(ca.SX(x), ca.SX(mx), None, None, tol)
            )
            assert value == fn(x) and m == 0.0
            if fn(x - r) != fn(x) or fn(x + r) != fn(x):
                assert conditioned == 0.0, (x, mx)
                checked[0] += 1
            elif fn(x - 2 * r) == fn(x) == fn(x + 2 * r):
                assert conditioned == 1.0, (x, mx)
                checked[1] += 1
    assert min(checked.values()) > 20


@pytest.mark.parametrize(
    "build, fn",
    [
        (ca.power, np.power),
        (ca.atan2, np.arctan2),
        (ca.hypot, np.hypot),
    ],
    ids=["pow", "atan2", "hypot"],
)
def test_the_magnitude_of_a_function_of_two_sums_is_its_first_order_error(build, fn):
    """f(a + c, b + d) at a = 5, c = -2, b = 1.5, d = 1: the operands are 3 (M = 7) and 2.5
    (M = 2.5), and M(f) is |df/dx| 7 + |df/dy| 2.5, the first-order propagation of both
    operands' errors, by central differences of numpy's function (each term exceeds |f| here),
    and at least |f|."""
    a, b, c, d = (ca.SX.sym(n) for n in "abcd")
    expr = build(a + c, b + d)
    m, conditioned = magnitude_function(ca.Function("f", [a, b, c, d], [expr]))(5, 1.5, -2, 1)
    assert float(conditioned) == 1.0
    x, y, mx, my = 3.0, 2.5, 7.0, 2.5
    dfdx = _derivative(lambda t: fn(t, y), x)
    dfdy = _derivative(lambda t: fn(x, t), y)
    expected = max(abs(dfdx) * mx + abs(dfdy) * my, abs(fn(x, y)))
    assert expected > abs(fn(x, y))  # the first-order term, not the floor, is what is checked
    assert float(m) == pytest.approx(expected, rel=1e-6)


_FIRST_ORDER_UNARY = {
    # name: (the operation on x, numpy's function, x = p + q as (p, q)): M(x) = |p| + |q|
    "SQ": (lambda x: x * x, np.square, (5.0, -2.0)),
    "TWICE": (lambda x: 2 * x, lambda t: 2 * t, (5.0, -2.0)),
    "INV": (lambda x: 1 / x, np.reciprocal, (5.0, -2.0)),
    "EXP": (ca.exp, np.exp, (2.0, -1.5)),
    "SIN": (ca.sin, np.sin, (2.0, -1.5)),
    "ATAN": (ca.atan, np.arctan, (2.0, -1.5)),
    "SQRT": (ca.sqrt, np.sqrt, (5.0, -2.0)),
}
_FIRST_ORDER_BINARY = {
    # name: (the operation, numpy's function); operands 3 (M = 7) and 2.5 (M = 2.5)
    "ADD": (lambda x, y: x + y, np.add),
    "SUB": (lambda x, y: x - y, np.subtract),
    "MUL": (lambda x, y: x * y, np.multiply),
    "DIV": (lambda x, y: x / y, np.divide),
}


@pytest.mark.parametrize("name", list(_FIRST_ORDER_UNARY) + list(_FIRST_ORDER_BINARY))
def test_the_magnitude_of_an_operation_is_the_first_order_error_through_its_operands(name):
    """M(f) = sum over the operands of |df/dx| M(x), by central differences of numpy's
    function, at operands that are sums whose terms outweigh their value (M(x) > |x|): what a
    relative perturbation of every term moves f by, to first order. Each case is chosen where
    that exceeds |f|, the least rounding of a function's own evaluation."""
    a, b, c, d = (ca.SX.sym(n) for n in "abcd")
    if name in _FIRST_ORDER_UNARY:
        build, fn, (p, q) = _FIRST_ORDER_UNARY[name]
        expr, point = build(a + c), (p, 0.0, q, 0.0)
        x = p + q
        expected = abs(_derivative(fn, x)) * (abs(p) + abs(q))
        value = fn(x)
    else:
        build, fn = _FIRST_ORDER_BINARY[name]
        expr, point = build(a + c, b + d), (5.0, 1.5, -2.0, 1.0)
        x, y = 3.0, 2.5
        expected = abs(_derivative(lambda t: fn(t, y), x)) * 7.0
        expected += abs(_derivative(lambda t: fn(x, t), y)) * 2.5
        value = fn(x, y)
    f = ca.Function("f", [a, b, c, d], [expr])
    assert getattr(ca, f"OP_{name}") in _ops_in(expr, [a, b, c, d])
    assert expected > abs(value)
    m, conditioned = magnitude_function(f)(*point)
    assert float(conditioned) == 1.0
    assert float(m) == pytest.approx(expected, rel=1e-6)


_TOL = 0.25
_GRID = np.arange(-2.0, 2.0 + 1e-9, 0.125)  # exact binary fractions, as are all reaches below
_REACH = (0.0, 0.5, 1.0, 2.0)  # M of an operand; 0: exact, no terms that round


def _rule(op, *operands):
    return [float(ca.evalf(v)) for v in OPERATIONS[op].rounding(*operands, _TOL)]


def _truth_values(t, r):
    """The truths `t != 0` can take when t is off by up to r."""
    return {bool(u) for u in (t - r, t, t + r)} | ({False} if t - r <= 0 <= t + r else set())


def _truth_clear(t, r):
    """t is clear of 0 by more than twice its reach, or exact."""
    return r == 0 or abs(t) > 2 * r


@pytest.mark.parametrize("name", ["SIGN", "NOT", "IF_ELSE_ZERO"])
def test_a_unary_jump_is_trusted_only_where_rounding_cannot_reach_it(name):
    """sgn, logical not and a selection's condition jump at 0: `conditioned` is 0 wherever the
    operand, off by up to tol M(x), can reach 0 (including |x| = tol M(x) exactly), and 1 where
    it is clear of 0 by twice that, or exact (M = 0: nothing rounds, C computes it exactly).
    Their values are exact: M is 0, or for a selection the selected value's."""
    op = getattr(ca, f"OP_{name}")
    for x in _GRID:
        for mx in _REACH:
            r = _TOL * mx
            operands = (ca.SX(x), ca.SX(mx), None, None)
            if name == "IF_ELSE_ZERO":
                operands = (ca.SX(x), ca.SX(mx), ca.SX(1.0), ca.SX(0.5))
            value, m, conditioned = _rule(op, *operands)
            # exact values (0, 1, sgn): no rounding, except a selected value's own
            if name == "SIGN":
                assert value == np.sign(x) and m == 0.0
            elif name == "NOT":
                assert value == float(x == 0) and m == 0.0
            else:
                assert (value, m) == ((1.0, 0.5) if x != 0 else (0.0, 0.0))
            if name == "SIGN":
                can_change = len({np.sign(u) for u in (x - r, x, x + r)}) > 1 or (
                    x - r <= 0 <= x + r and x != 0
                )
                clear = abs(x) > 2 * r
            else:
                can_change = len(_truth_values(x, r)) > 1
                clear = _truth_clear(x, r)
            if can_change:
                assert conditioned == 0.0, (x, mx)
            elif clear:
                assert conditioned == 1.0, (x, mx)


_EXPECTED_TRUTH = {
    "LT": lambda x, y: x < y,
    "LE": lambda x, y: x <= y,
    "EQ": lambda x, y: x == y,
    "NE": lambda x, y: x != y,
    "AND": lambda x, y: x != 0 and y != 0,
    "OR": lambda x, y: x != 0 or y != 0,
}


@pytest.mark.parametrize("name", list(_EXPECTED_TRUTH))
def test_a_comparison_or_logic_is_trusted_only_where_rounding_cannot_flip_it(name):
    """A comparison flips where its operands, each off by up to tol M, can meet (including at
    |x - y| = tol (M(x) + M(y)) exactly); `and`/`or` where either operand's truth can flip:
    `conditioned` is 0 there, and 1 where they are clear of it by twice that reach (for
    `and`/`or`, each operand clear of 0 or exact). Their values, 0 or 1, are exact: M is 0."""
    op = getattr(ca, f"OP_{name}")
    pairs = [(x, y) for x in _GRID[::2] for y in _GRID[::3]]
    for x, y in pairs:
        for mx in _REACH:
            for my in (0.0, 1.0):
                rx, ry = _TOL * mx, _TOL * my
                value, m, conditioned = _rule(op, ca.SX(x), ca.SX(mx), ca.SX(y), ca.SX(my))
                assert value == float(_EXPECTED_TRUTH[name](x, y)) and m == 0.0
                if name in ("AND", "OR"):
                    can_change = len(_truth_values(x, rx)) > 1 or len(_truth_values(y, ry)) > 1
                    clear = _truth_clear(x, rx) and _truth_clear(y, ry)
                else:
                    d, reach = x - y, rx + ry
                    signs = {np.sign(u) for u in (d - reach, d, d + reach)}
                    can_change = len(signs | ({0.0} if d - reach <= 0 <= d + reach else set())) > 1
                    clear = abs(d) > 2 * reach
                if can_change:
                    assert conditioned == 0.0, (x, mx, y, my)
                elif clear:
                    assert conditioned == 1.0, (x, mx, y, my)


def _corner_quotients(x, rx, y, ry):
    """x'/y' at the corners of [x - rx, x + rx] x [y - ry, y + ry]."""
    return [(x + sx * rx) / (y + sy * ry) for sx in (-1, 1) for sy in (-1, 1)]


def test_fmod_is_trusted_only_where_rounding_cannot_move_its_quotient_across_an_integer():
    """fmod(a, b) = a - trunc(a/b) b jumps by |b| where a/b crosses a non-zero integer, from
    either side: fmod(1.75, 1) with a off by 0.25 can be fmod(2, 1) = 0. `conditioned` is 0
    wherever a and b, each off by up to tol M, can change trunc(a/b) (the quotient over the
    box of their values is extreme at its corners), and 1 where the quotient stays clear of
    every integer over twice that box. M(fmod) is M(a) + |trunc(a/b)| M(b)."""
    checked = {0: 0, 1: 0}
    for x in np.arange(-3.0, 3.0 + 1e-9, 0.125):
        for y in (-2.0, -1.0, -0.5, 0.5, 1.0, 2.0):
            for mx, my in ((0.0, 0.0), (0.5, 0.0), (1.0, 0.0), (2.0, 0.0), (1.0, 0.5)):
                value, m, conditioned = _rule(ca.OP_FMOD, ca.SX(x), ca.SX(mx), ca.SX(y), ca.SX(my))
                assert value == np.fmod(x, y)
                assert m == mx + abs(np.trunc(x / y)) * my  # v = a - trunc(a/b) b
                rx, ry = _TOL * mx, _TOL * my
                if len({np.trunc(q) for q in _corner_quotients(x, rx, y, ry)}) > 1:
                    assert conditioned == 0.0, (x, mx, y, my)
                    checked[0] += 1
                else:
                    q = _corner_quotients(x, 2 * rx, y, 2 * ry)
                    if np.floor(min(q)) == np.floor(max(q)) and min(q) != np.floor(min(q)):
                        assert conditioned == 1.0, (x, mx, y, my)
                        checked[1] += 1
    assert min(checked.values()) > 50


@pytest.mark.parametrize("op", sorted(OPERATIONS))
def test_every_rounding_rule_carries_the_value_of_its_operation(op):
    """The value a rule passes on to the rules of what uses it is the operation's own value,
    as CasADi computes it, at operands inside every operation's domain."""
    o = OPERATIONS[op]
    for x in (0.3, 1.3, -0.6):
        if o.arity == 1:
            expected = float(ca.evalf(ca.SX.unary(op, ca.SX(x))))
            value = _rule(op, ca.SX(x), ca.SX(abs(x)), None, None)[0]
        else:
            y = 0.6
            expected = float(ca.evalf(ca.SX.binary(op, ca.SX(x), ca.SX(y))))
            value = _rule(op, ca.SX(x), ca.SX(abs(x)), ca.SX(y), ca.SX(y))[0]
        if np.isfinite(expected):
            assert value == expected, (o.name, x)


@pytest.mark.parametrize("op", sorted(OPERATIONS))
def test_every_operation_has_as_many_operands_as_casadis_constructor_reads(op):
    """CasADi's two-operand constructor ignores the second operand of a one-operand operation
    (`SX.binary(OP_SIN, a, b)` is sin(a)): the table's arity is 2 exactly where the result
    depends on it, for the operations too that CasADi simplifies away when built alone (a copy,
    OP_ASSIGN, is `a`)."""
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    reads_b = bool(ca.depends_on(ca.SX.binary(op, a, b), b))
    assert OPERATIONS[op].arity == (2 if reads_b else 1), OPERATIONS[op].name

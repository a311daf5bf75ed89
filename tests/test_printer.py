"""The SX -> C printer against CasADi's own evaluation, compiled with the project's flags."""

import re
import subprocess

import casadi as ca
import cffi
import numpy as np
import pytest

from asmcgen.build import host_compiler
from asmcgen.cflags import C_OPTIMIZE, C_STANDARD, C_WARNINGS
from asmcgen.codegen.printer import Printer

N_IN = 4


def _compile(tmp_path, exprs, precision):
    real = "real_t"
    p = Printer(real=real, precision=precision, helper_prefix="t_")
    body = p.assignments([(f"out[{i}]", e, False) for i, e in enumerate(exprs)])
    src = "\n".join(
        [
            "#include <math.h>",
            f"typedef {precision} {real};",
            *p.helpers(),
            f"void f(const {real} *in, {real} *out);",
            f"void f(const {real} *in, {real} *out)",
            "{",
            *("    " + line for line in body),
            "}",
            "",
        ]
    )
    (tmp_path / "f.c").write_text(src)
    lib = tmp_path / "libf.so"
    proc = subprocess.run(
        [
            host_compiler(),
            C_STANDARD,
            *C_WARNINGS,
            C_OPTIMIZE,
            "-fPIC",
            "-shared",
            str(tmp_path / "f.c"),
            "-o",
            str(lib),
            "-lm",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr + src
    ffi = cffi.FFI()
    ffi.cdef(f"typedef {precision} {real}; void f(const {real} *in, {real} *out);")
    return ffi, ffi.dlopen(str(lib)), src


def _inputs():
    return [ca.SX.sym(f"in[{i}]") for i in range(N_IN)]


def _random_tree(rng, leaves, depth):
    """An expression over every operation the printer spells, built by CasADi's own operators."""
    if depth == 0 or rng.random() < 0.15:
        return (
            leaves[rng.integers(len(leaves))]
            if rng.random() < 0.8
            else ca.SX(float(rng.choice([-2.5, 0.5, 3.0, 1e-3, 1.0, -1.0])))
        )
    a = _random_tree(rng, leaves, depth - 1)
    b = _random_tree(rng, leaves, depth - 1)
    ops = [
        lambda: a + b,
        lambda: a - b,
        lambda: a * b,
        lambda: a / (2.0 + b * b),
        lambda: -a,
        lambda: ca.sin(a),
        lambda: ca.cos(a),
        lambda: ca.tanh(a),
        lambda: ca.fabs(a),
        lambda: ca.sign(a),
        lambda: ca.fmin(a, b),
        lambda: ca.fmax(a, b),
        lambda: a * a,
        lambda: 2 * a,
        lambda: ca.sqrt(1.0 + a * a),
        lambda: ca.exp(ca.tanh(a)),
        lambda: ca.atan2(a, b),
        lambda: ca.if_else(a < b, a, b),
        lambda: ca.log(1.0 + a * a),
    ]
    return ops[rng.integers(len(ops))]()


@pytest.mark.parametrize("seed", range(6))
def test_random_expressions_match_casadi_in_double(tmp_path, seed):
    rng = np.random.default_rng(seed)
    x = _inputs()
    exprs = [_random_tree(rng, x, 6) for _ in range(5)]
    ffi, lib, _ = _compile(tmp_path, exprs, "double")
    f = ca.Function("f", x, exprs)
    for _ in range(200):
        v = rng.uniform(-3, 3, N_IN)
        out = ffi.new("real_t[]", len(exprs))
        lib.f(ffi.new("real_t[]", v.tolist()), out)
        expected = np.array([float(o) for o in f(*v)])
        got = np.array(list(out))
        # The printer reproduces CasADi's operations in CasADi's order: bit for bit.
        assert np.array_equal(got, expected), (v, got, expected)


def test_float_build_has_no_double_arithmetic(tmp_path):
    x = _inputs()
    e = [ca.sin(x[0]) * 0.1 + ca.fmin(ca.fabs(x[1]), 2.0) * ca.sign(x[2]) + ca.tanh(x[3] / 0.05)]
    ffi, lib, src = _compile(tmp_path, e, "float")  # -Wdouble-promotion -Werror compiles it
    body = src.split("void f(const real_t *in, real_t *out)\n", 1)[1]
    assert re.search(r"\b(sin|cos|fabs|fmin|fmax|tanh)\(", body) is None
    for lit in re.findall(r"(?<![\w\]])(\d+\.\d*(?:e[-+]?\d+)?)(f?)", src):
        assert lit[1] == "f", f"double literal {lit[0]} in a float build"
    out = ffi.new("real_t[]", 1)
    v = [0.3, -1.5, 0.7, 0.01]
    lib.f(ffi.new("real_t[]", v), out)
    ref = np.sin(np.float32(0.3)) * 0.1 + 1.5 + np.tanh(np.float32(0.01) / np.float32(0.05))
    assert out[0] == pytest.approx(float(ref), rel=1e-6)


def test_order_of_evaluation_is_kept():
    """a - (b - c) and a / (b * c) keep their parentheses; (a - b) - c needs none."""
    a, b, c = (ca.SX.sym(n) for n in "abc")
    p = Printer(real="r", precision="double")

    def line(e):
        return p.assignments([("o", e, False)])[-1]

    assert line(a - (b - c)) == "o = a - (b - c);"
    assert line((a - b) - c) == "o = a - b - c;"
    assert line(a / (b * c)) == "o = a/(b*c);"
    assert line((a + b) * c) == "o = (a + b)*c;"
    assert line(-(a + b)) == "o = -(a + b);"
    assert line(-ca.logic_not(a)) == "o = -((r)!a);"  # a minus of a conversion
    assert line(-(a < b)) == "o = -((r)(a < b));"


def test_common_subexpressions_are_computed_once():
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    shared = ca.sin(a * b)
    p = Printer(real="r", precision="double")
    lines = p.assignments([("o", shared * shared + shared, False)])
    assert sum(line.count("sin(") for line in lines) == 1
    assert lines[0].startswith("const r t1 = sin(a*b);")


def test_literals_round_trip_exactly():
    p = Printer(real="r", precision="double")
    for v in (0.1, 1e-300, 2.0 / 3.0, 9.8, 1e22, 123456789.125):
        assert float(p.literal(v)) == v
    assert Printer(real="r", precision="float").literal(0.05) == "0.05f"
    assert p.literal(4.0) == "4.0"


def test_an_operation_without_a_c_spelling_is_refused():
    """erfinv has no C99 function: the printer must refuse it, not emit something else."""
    a = ca.SX.sym("a")
    p = Printer(real="r", precision="double")
    with pytest.raises(NotImplementedError):
        p.assignments([("o", ca.erfinv(a) + a, False)])


def test_an_operation_of_a_form_the_printer_does_not_know_is_refused(monkeypatch):
    """A table entry whose form has no printer is refused by name, not printed as nothing."""
    import dataclasses

    from asmcgen.codegen import operations

    sin = operations.OPERATIONS[ca.OP_SIN]
    monkeypatch.setitem(operations.OPERATIONS, ca.OP_SIN, dataclasses.replace(sin, form="bogus"))
    a = ca.SX.sym("a")
    with pytest.raises(NotImplementedError, match="'bogus'"):
        Printer(real="r", precision="double").assignments([("o", ca.sin(a) + a, False)])


_LITERAL = re.compile(r"\(?-?(\d+\.\d*(e[-+]?\d+)?|\d+e[-+]?\d+)\)?")


def test_a_bare_input_or_literal_is_repeated_and_never_given_a_temporary():
    """A value used more than once is computed once into a temporary, but a name or a literal
    is free to repeat: no `const r t1 = y->z;` or `const r t2 = 2.5;`, which would only make
    the C harder to read. Every temporary the printer declares holds real work (an operator or
    a call) and is used at least twice."""
    a, b, c = (ca.SX.sym(n) for n in "abc")
    k, m = ca.SX(2.5), ca.SX(-0.5)  # one constant node each, used several times
    work = ca.sin(a * b)
    exprs = [k * a + k * b + m * c + m * a, a * a + c * c * k, work * work + b * m]
    spelling = {"a": "y->z", "b": "x[1]", "c": "c"}
    p = Printer(real="r", precision="double", spelling=spelling)
    lines = p.assignments([(f"o{i}", e, True) for i, e in enumerate(exprs)])
    body = "\n".join(lines)
    temps = {}
    for line in lines:
        found = re.fullmatch(r"const r (t\d+) = (.*);", line)
        if found:
            temps[found[1]] = found[2]
    for t, rhs in temps.items():
        assert rhs not in spelling.values() and not _LITERAL.fullmatch(rhs), (t, rhs)
        assert re.search(r"[-+*/(]", rhs), (t, rhs)
        assert len(re.findall(rf"\b{t}\b", body)) >= 3, (t, body)  # declared, then used twice
    assert len(temps) == 1  # sin(a*b), the one piece of work used twice
    # the inputs and the constants are spelled out at every use
    assert body.count("y->z") >= 4 and body.count("x[1]") >= 3
    assert body.count("2.5") >= 3 and body.count("(-0.5)") >= 3


def test_a_negative_literal_is_parenthesized_as_an_operand_of_arithmetic_only():
    """`a + (-0.5)`, never `a + -0.5` or `a*-0.5`; in a comparison it needs no parentheses, and
    a positive literal never gets them."""
    a = ca.SX.sym("a")
    p = Printer(real="r", precision="double")

    def line(e):
        return p.assignments([("o", e, False)])[-1]

    assert line(a + (-0.5)) == "o = a + (-0.5);"
    assert line(a - (-0.5)) == "o = a - (-0.5);"
    assert line(a * (-0.5)) == "o = (-0.5)*a;"
    assert line(a / (-0.5)) == "o = a/(-0.5);"
    assert line(-(ca.SX(-0.5) * a)) == "o = -((-0.5)*a);"
    assert line(a < -0.5) == "o = (r)(a < -0.5);"
    assert line(a + 0.5) == "o = a + 0.5;"
    assert line(a * 0.5) == "o = 0.5*a;"


def test_a_subexpression_built_twice_is_still_computed_once():
    """Two separately built copies of sin(a*b) are one value to CasADi's common-subexpression
    elimination: the C computes it once, into one temporary."""
    a, b, c = (ca.SX.sym(n) for n in "abc")
    p = Printer(real="r", precision="double")
    lines = p.assignments([("o", ca.sin(a * b) * c + ca.sin(a * b), False)])
    assert sum(line.count("sin(") for line in lines) == 1
    assert sum(line.count("a*b") for line in lines) == 1


def test_a_doubled_or_inverted_product_is_computed_in_casadis_order(tmp_path):
    """2*(a*b) is not (2*a)*b where 2*a overflows: at a = 1e308, b = 0.5 CasADi gives 1e308 and
    the C must too, not infinity; likewise 2*(a/c). And 1/(a*b) is the inverse of the product,
    not (1/a)*b."""
    x = _inputs()
    exprs = [2 * (x[0] * x[1]), 2 * (x[0] / x[2]), 1 / (x[2] * x[3])]
    ffi, lib, _ = _compile(tmp_path, exprs, "double")
    v = [1e308, 0.5, 2.0, 4.0]
    out = ffi.new("real_t[]", len(exprs))
    lib.f(ffi.new("real_t[]", v), out)
    expected = [float(o) for o in ca.Function("f", x, exprs)(*v)]
    assert expected == [1e308, 1e308, 0.125]  # CasADi's own evaluation
    assert list(out) == expected


@pytest.mark.parametrize("precision", ["double", "float"])
def test_nan_and_infinite_constants_are_c_expressions_of_their_value(tmp_path, precision):
    """A NaN, +inf or -inf in an expression is written as C's NAN or INFINITY of the real type
    (repr's `nan` and `inf` are not C), and the compiled function returns what CasADi does."""
    x = _inputs()
    exprs = [ca.SX(np.nan), ca.SX(np.inf), ca.SX(-np.inf), x[0] + np.inf, x[0] - np.inf]
    ffi, lib, _ = _compile(tmp_path, exprs, precision)
    out = ffi.new("real_t[]", len(exprs))
    lib.f(ffi.new("real_t[]", [1.5, 0.0, 0.0, 0.0]), out)
    expected = [float(o) for o in ca.Function("f", x, exprs)(1.5, 0.0, 0.0, 0.0)]
    assert np.isnan(expected[0]) and np.isnan(out[0])
    assert list(out)[1:] == expected[1:] == [np.inf, -np.inf, np.inf, -np.inf]


def test_a_condition_is_spelled_as_the_bare_comparison():
    """An `if` condition is the comparison itself, `a < b`, without the conversion to the real
    type that its value as an operand carries; a non-comparison is spelled as it is."""
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    p = Printer(real="r", precision="double")
    assert p.condition(a < b) == ([], "a < b")
    assert p.condition(ca.logic_and(a < b, b < 2)) == ([], "(r)(a < b) && (r)(b < 2.0)")
    assert p.condition(a + b) == ([], "a + b")
    lines, cond = p.condition(ca.sin(a) < ca.sin(a) * b)
    assert lines == ["const r t1 = sin(a);"] and cond == "t1 < t1*b"


def test_an_identity_operation_is_its_operand_as_it_is(monkeypatch):
    """An operation of the identity form (a copy) is printed as its operand, computed where it
    stands: `sin` recast as a copy gives `a*b + c`, nothing more, nothing named."""
    import dataclasses

    from asmcgen.codegen import operations

    sin = operations.OPERATIONS[ca.OP_SIN]
    copy = dataclasses.replace(sin, form="identity")
    monkeypatch.setitem(operations.OPERATIONS, ca.OP_SIN, copy)
    a, b, c = (ca.SX.sym(n) for n in "abc")
    lines = Printer(real="r", precision="double").assignments([("o", ca.sin(a * b) + c, False)])
    assert lines == ["o = a*b + c;"]


def test_a_two_operand_operation_of_a_form_the_printer_does_not_know_is_refused(monkeypatch):
    """As for one operand: a table entry of two operands whose form has no printer is refused
    by name, not printed as nothing."""
    import dataclasses

    from asmcgen.codegen import operations

    atan2 = operations.OPERATIONS[ca.OP_ATAN2]
    bogus = dataclasses.replace(atan2, form="bogus")
    monkeypatch.setitem(operations.OPERATIONS, ca.OP_ATAN2, bogus)
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    with pytest.raises(NotImplementedError, match="'bogus'"):
        Printer(real="r", precision="double").assignments([("o", ca.atan2(a, b) + a, False)])

"""Behaviours that a mutation campaign (`make mutate`) found no test pinning down, each checked
here against an expectation of its own: what the printer promises about its temporaries, ..."""

import re

import casadi as ca
import numpy as np
import pytest

from asmcgen.codegen.printer import Printer, wrap
from asmcgen.laws.base import Program, StateArray


def test_a_named_subexpression_is_never_copied_into_another_temporary():
    """A shared value is computed into one temporary; an operation that refers to its operand
    twice (a square, `t1*t1`) uses that name as it is, without `const r t2 = t1;`."""
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    shared = ca.sin(a * b)
    lines = Printer(real="r", precision="double").assignments(
        [("o", shared**2 + (shared + 1) ** 2 * shared, False)]
    )
    temps = [ln for ln in lines if ln.startswith("const r ")]
    assert not [ln for ln in temps if re.fullmatch(r"const r t\d+ = t\d+;", ln)], lines
    assert sum("sin(" in ln for ln in lines) == 1
    assert re.search(r"\b(t\d+)\*\1\b", "\n".join(lines)), lines  # the square of the name


def _first_piece(line):
    """The piece a continuation line starts with: its operator and the words up to the next
    operator or up to a comma (the places the printer may break at)."""
    toks = line.strip().split(" ")
    piece = [toks[0]]
    for tok in toks[1:]:
        if tok in OPS or piece[-1].endswith(","):
            break
        piece.append(tok)
    return " ".join(piece)


OPS = ("+", "-", "*", "/", "<=", "&&", "?", ":")


def test_wrapped_lines_keep_within_the_width_and_break_only_where_needed():
    """wrap() against its contract, on random statements: every line is at most `width`
    characters (each piece here fits), the pieces read back as the statement, and a line ends
    only where the next piece would not have fitted on it."""
    rng = np.random.default_rng(3)
    words = ["a", "bb", "t12", "sin(x)", "y->phi", "2.5", "fmax(u,", "v)"]
    for _ in range(300):
        toks = [str(rng.choice(words))]
        for _ in range(int(rng.integers(2, 30))):
            toks += [str(rng.choice(OPS)), str(rng.choice(words))]
        code = " ".join(toks) + ";"
        width = int(rng.integers(20, 60))  # above the longest piece and its indent
        lines = wrap(code, width)
        assert all(len(ln) <= width for ln in lines), (width, lines)
        assert " ".join(ln.strip() for ln in lines) == code
        for ln, nxt in zip(lines, lines[1:]):
            assert len(ln) + 1 + len(_first_piece(nxt)) > width, (width, ln, nxt)


def test_a_command_is_assigned_once_and_only_to_u1_to_u4():
    prog = Program("toy", [StateArray("x", ("x0",), (0.0,), "unused")])
    with pytest.raises(ValueError, match="'U5' unknown"):
        prog.command("U5", ca.SX(1.0))
    prog.command("U1", ca.SX(1.0))
    with pytest.raises(ValueError, match="'U1' unknown or assigned twice"):
        prog.command("U1", ca.SX(2.0))

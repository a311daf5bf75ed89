"""Behaviours that a mutation campaign (`make mutate`) found no test pinning down, each checked
here against an expectation of its own: what the printer promises about its temporaries, ..."""

import dataclasses
import itertools
import re

import casadi as ca
import numpy as np
import pytest

from asmcgen import config
from asmcgen.codegen.printer import Printer, wrap
from asmcgen.laws import adrc
from asmcgen.laws.base import Program, StateArray

from conftest import make_config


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


def test_a_state_element_is_updated_once():
    """Each element of the state has one next value: a second update of it is refused."""
    prog = Program("toy", [StateArray("x", ("x0", "x1"), (0.0, 0.0), "unused")])
    prog.update("x", 0, ca.SX(1.0))
    prog.update("x", 1, ca.SX(1.0))
    with pytest.raises(ValueError, match=re.escape("state x[0] updated twice")):
        prog.update("x", 0, ca.SX(2.0))


def test_a_cos_floor_of_zero_emits_no_floor():
    """README: cos_floor = 0 turns the floor off: the step divides by cos(phi) cos(theta) itself,
    with no floor constant and no TILT_FLOOR test, in every law."""
    from asmcgen import laws
    from asmcgen.laws.base import Flag

    for law in ("asmc", "lqr", "adrc"):
        on = laws.build(make_config(law=law))
        off = laws.build(make_config(law=law, **{"guards.cos_floor": 0.0}))
        assert "cos_floor" in {c.name for c in on.constants}, law
        assert "cos_floor" not in {c.name for c in off.constants}, law
        assert not [st for st in off.statements if isinstance(st, Flag)], law


# --- config.py -------------------------------------------------------------------------------


def test_a_quoted_value_is_cut_after_60_characters_and_not_before():
    """A message quotes a bad value by its repr, cut to 60 characters and `...`."""
    exactly = "x" * 58  # its repr, with the quotes, is 60 characters
    assert config._shown(exactly) == repr(exactly)
    assert config._shown(exactly + "y") == repr(exactly + "y")[:60] + "..."


def test_a_scenario_without_bounds_gets_the_documented_ones():
    """README, configuration table: scenario.bounds defaults to 0.02 m, 0.01, 0.01, 0.01 rad."""
    cfg = make_config(**{"scenario.name": "hover"})
    assert cfg.scenario is not None and cfg.scenario.bounds == (0.02, 0.01, 0.01, 0.01)


def test_the_thrust_curve_is_k2_pwm_squared_plus_k1_pwm():
    m = config.Motors(pwm_max=500.0, thrust_k2=2e-5, thrust_k1=3e-3)
    for pwm in (0.0, 1.0, 250.0, 500.0):
        assert m.thrust(pwm) == pytest.approx(2e-5 * pwm**2 + 3e-3 * pwm, rel=1e-15, abs=0)
    assert m.f_max == pytest.approx(2e-5 * 500**2 + 3e-3 * 500, rel=1e-15)


def test_rotor_limits_are_the_extremes_of_the_allocation_over_the_rotor_range():
    """Every corner of [F_min, F_max]^4 through U = A F (eq. 5, rows as in mixer.h): the
    smallest and largest U1..U4 over them are the limits the vehicle reports."""
    A = np.array([[1, 1, 1, 1], [1, -1, 1, -1], [-1, -1, 1, 1], [1, -1, -1, 1]], float)
    v = make_config().vehicle
    v = dataclasses.replace(v, thrust_min=0.3, thrust_max=4.1)
    corners = np.array(list(itertools.product((0.3, 4.1), repeat=4))) @ A.T
    lo, hi = v.rotor_limits()
    np.testing.assert_allclose(lo, corners.min(axis=0), rtol=1e-15)
    np.testing.assert_allclose(hi, corners.max(axis=0), rtol=1e-15)


# --- laws/adrc.py ----------------------------------------------------------------------------


def test_an_adrc_loop_on_the_unit_circle_is_refused(monkeypatch):
    """Marginal stability is not stability: a spectral radius of exactly 1 is refused, one
    just below it is accepted."""
    cfg = make_config(law="adrc")
    assert adrc.check(cfg) == []
    for radius, refused in ((1.0, True), (1 - 1e-12, False), (1.5, True)):
        monkeypatch.setattr(adrc, "closed_loop", lambda *a, r=radius: np.diag([r, 0.5]))
        keys = [f.key for f in adrc.check(cfg)]
        assert keys == ([f"adrc.omega_c[{i}]" for i in range(4)] if refused else []), radius

"""The law layer is free of C: its symbols are typed references (measurement field, reference
field, state element, command field) that only the renderer spells."""

import ast
from pathlib import Path

import casadi as ca
import pytest

from asmcgen import laws
from asmcgen.laws.base import (
    Assign,
    CommandField,
    Flag,
    Let,
    MeasurementField,
    ReferenceField,
    StateElement,
)

from conftest import make_config

LAWS_DIR = Path(laws.__file__).parent


@pytest.mark.parametrize("module", sorted(p.name for p in LAWS_DIR.glob("*.py")))
def test_no_c_syntax_in_the_law_layer(module):
    """No string the code of laws/ uses spells a C access: no `->`, no `next.`/`cmd.` member
    (docstrings, which may write `f(x) -> y`, aside)."""
    tree = ast.parse((LAWS_DIR / module).read_text(encoding="utf-8"))
    docstrings = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr)}
    strings = [
        node.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and id(node) not in docstrings
    ]
    for s in strings:
        assert "->" not in s and "next." not in s and "cmd." not in s, (module, s)


@pytest.mark.parametrize("law", laws.LAWS.names())
def test_every_symbol_a_law_reads_is_typed(law):
    program = laws.build(
        make_config(law=law, **{"guards.u_min": [-1e4] * 4, "guards.u_max": [1e4] * 4})
    )
    lets = {st.sym.name() for st in program.statements if isinstance(st, Let)}
    constants = {c.name for c in program.constants}
    for st in program.statements:
        if isinstance(st, (Let, Assign, Flag)):
            for v in ca.symvar(st.expr):
                name = v.name()
                assert name in lets or name in constants or name in program.inputs, name
        if isinstance(st, Assign):
            assert isinstance(st.target, (CommandField, StateElement))
    kinds = {type(r) for r in program.inputs.values()}
    assert {MeasurementField, ReferenceField, StateElement} <= kinds
    assert program.inputs["measurement:phi"] == MeasurementField("phi")

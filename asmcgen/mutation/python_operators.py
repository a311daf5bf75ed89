"""Single-point mutants of Python modules: cosmic-ray's operators (`pip install cosmic-ray`),
applied through its own parso-based mutation visitor, plus statement deletion, which cosmic-ray
does not have, written as a cosmic-ray operator.

cosmic-ray's own session runner mutates the files in place and runs one test command for the
whole tree; the campaign uses only its operators and its `mutate_code`, so that each mutant runs
in a copy of the tree against the tests of its file (see `campaign`).
"""

from __future__ import annotations

from dataclasses import dataclass

# Operator -> cosmic-ray operators. Only those that make a different program: the bitwise and
# floor-division variants of cosmic-ray's binary replacements mostly give code that raises on
# floats, which tells nothing about the tests.
COSMIC_RAY = {
    "arithmetic": (
        "core/ReplaceBinaryOperator_Add_Sub",
        "core/ReplaceBinaryOperator_Sub_Add",
        "core/ReplaceBinaryOperator_Mul_Div",
        "core/ReplaceBinaryOperator_Div_Mul",
    ),
    "comparison": (
        "core/ReplaceComparisonOperator_Lt_LtE",
        "core/ReplaceComparisonOperator_LtE_Lt",
        "core/ReplaceComparisonOperator_Gt_GtE",
        "core/ReplaceComparisonOperator_GtE_Gt",
        "core/ReplaceComparisonOperator_Eq_NotEq",
        "core/ReplaceComparisonOperator_NotEq_Eq",
        "core/ReplaceComparisonOperator_Is_IsNot",
        "core/ReplaceComparisonOperator_IsNot_Is",
    ),
    "boolean": (
        "core/ReplaceAndWithOr",
        "core/ReplaceOrWithAnd",
        "core/ReplaceTrueWithFalse",
        "core/ReplaceFalseWithTrue",
        "core/ReplaceUnaryOperator_Delete_Not",
    ),
    "constant": ("core/NumberReplacer",),
    "sign": ("core/ReplaceUnaryOperator_USub_UAdd",),
}
STATEMENT = "statement"


def available() -> bool:
    try:
        import cosmic_ray  # noqa: F401
    except ImportError:
        return False
    return True


def _delete_statement_operator():
    """cosmic-ray's Operator for statement deletion: an assignment, a bare call, a `return` or a
    `raise` becomes `pass`."""
    import parso
    from cosmic_ray.operators.operator import Example, Operator

    def deletable(node) -> bool:
        if node.parent is None or node.parent.type != "simple_stmt":
            return False
        if node.type == "expr_stmt":
            # not an annotated name (a dataclass field): deleting it breaks the class, not
            # a behaviour
            return not any(c.type == "annassign" for c in node.children)
        if node.type in ("return_stmt", "raise_stmt"):
            return True
        # a call on its own line (not a docstring, not a bare name)
        return (
            node.type in ("atom_expr", "power")
            and node.children[-1].type == "trailer"
            and node.children[-1].children[0].value == "("
        )

    class DeleteStatement(Operator):
        def mutation_positions(self, node):
            if deletable(node):
                yield (node.start_pos, node.end_pos)

        def mutate(self, node, index):
            first = node.get_first_leaf()
            return parso.python.tree.Keyword("pass", first.start_pos, prefix=first.prefix)

        @classmethod
        def examples(cls):
            return (Example("x = 1\n", "pass\n"),)

    return DeleteStatement()


@dataclass(frozen=True)
class PySite:
    """One mutant: occurrence `occurrence` of cosmic-ray operator `name` (or of statement
    deletion) in the module."""

    name: str
    occurrence: int
    operator: str
    line_no: int

    def _operator(self):
        if self.name == STATEMENT:
            return _delete_statement_operator()
        import cosmic_ray.plugins

        return cosmic_ray.plugins.get_operator(self.name)()

    def apply(self, text: str) -> str:
        from cosmic_ray.mutating import mutate_code

        out = mutate_code(text, self._operator(), self.occurrence)
        if out is None:
            raise ValueError(f"no occurrence {self.occurrence} of {self.name}")
        return out

    def line(self, text: str) -> int:
        return self.line_no

    def describe(self, text: str) -> str:
        old = text.splitlines()[self.line_no - 1].strip()
        new = self.apply(text).splitlines()[self.line_no - 1].strip()
        return f"{self.operator}: {old} -> {new}"


def sites(text: str) -> list[PySite]:
    """Every mutant of the module's source `text`."""
    import cosmic_ray.plugins
    from cosmic_ray.ast import ast_nodes, get_ast

    tree = get_ast(text)
    nodes = list(ast_nodes(tree))
    out = []
    ops = [
        (name, op, cosmic_ray.plugins.get_operator(name)())
        for op, names in COSMIC_RAY.items()
        for name in names
    ]
    ops.append((STATEMENT, STATEMENT, _delete_statement_operator()))
    lines = text.splitlines()
    for name, op, operator in ops:
        k = 0
        for node in nodes:
            for start, _ in operator.mutation_positions(node):
                # Decorator arguments are left alone: `@dataclass(frozen=False)` makes a value
                # mutable that nothing mutates, which changes nothing that runs.
                if not lines[start[0] - 1].lstrip().startswith("@"):
                    out.append(PySite(name, k, op, start[0]))
                k += 1
    return out

"""The generated code keeps the renderer's line limit and the style of its helpers: every
file-scope name carries the configuration's prefix."""

import re

import pytest

from asmcgen import batch, laws, pipeline
from asmcgen.codegen.printer import wrap
from asmcgen.codegen.render import LINE_LIMIT
from asmcgen.config import shipped_config_path
from asmcgen.plants import PLANTS

from conftest import make_config


@pytest.mark.parametrize("shipped", pipeline.shipped_configs())
def test_generated_files_keep_the_line_limit_and_prefix_their_constants(shipped):
    cfg = laws.load_config(shipped_config_path(shipped))
    _, files = pipeline.generate(cfg)
    for name, text in files.items():
        for line in text.splitlines():
            assert len(line) <= LINE_LIMIT, (name, line)
    statics = re.findall(r"^static (?:const \w+|inline \w+) (\w+)", files[f"{shipped}.c"], re.M)
    assert statics and all(s.startswith(f"{cfg.name}_") for s in statics), statics


@pytest.mark.parametrize("plant", PLANTS.names())
def test_the_batch_runner_keeps_the_line_limit(plant):
    src = batch.runner_source(make_config(), plant)
    assert max(len(line) for line in src.splitlines()) <= LINE_LIMIT


def test_wrap_breaks_before_operators_and_after_commas_only():
    code = "x = " + " + ".join(f"alpha{i}*beta{i}" for i in range(20)) + ";"
    lines = wrap(code, 60)
    assert all(len(line) <= 60 for line in lines) and len(lines) > 1
    assert all(line.startswith("    + ") for line in lines[1:])
    assert " ".join(line.strip() for line in lines) == code  # nothing lost or reordered
    call = "y = f(" + ", ".join(f"argument{i}" for i in range(12)) + ");"
    assert all(line.endswith(",") for line in wrap(call, 50)[:-1])


def test_the_readme_commands_table_is_one_table_covering_every_command():
    """No blank line inside it (a blank line would end the Markdown table), and a row for every
    subcommand the parser knows."""
    from asmcgen import cli

    from conftest import ROOT

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    start = text.index("| command | what it does |")
    table = text[start : text.index("\n\n", start)].splitlines()
    assert all(line.startswith("| ") and line.endswith(" |") for line in table)
    parser = cli._parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices
    for name in commands:
        assert any(line.startswith(f"| `asmcgen {name}") for line in table), name

"""The mutation-testing harness (`make mutate`): its operators, and a smoke campaign of three
mutants whose fates are known, so that the harness itself stays working."""

import re
from pathlib import Path

import pytest

from asmcgen.mutation import c_operators, campaign, equivalents, python_operators

from conftest import ROOT

C_SNIPPET = """\
#include <math.h>
#define TWICE(x) (2 * (x))
/* a comment: a + b, x < y */
static const double K = 1.5; /* K */
uint32_t f(double a, double b, double *out, const char *s)
{
    uint32_t flags = 0u;
    const {{ real }} t = {{ a + b }};
    if (!(a < b) && a >= 0.0 || b == 2.0) {
        flags |= 4u;
    }
    out[0] = a*b - K;
    out[1] = -a / b;
    g("x - y");
    return flags | 1u;
}
"""


def _mutants(text):
    return {(s.operator, s.apply(text)) for s in c_operators.sites(text)}


def test_c_mutants_cover_every_operator_and_only_code():
    muts = _mutants(C_SNIPPET)
    assert {op for op, _ in muts} == set(c_operators.OPERATORS)
    expect = [
        ("arithmetic", "out[0] = a/b - K;"),
        ("arithmetic", "out[0] = a*b + K;"),
        ("arithmetic", "out[1] = -a * b;"),
        ("comparison", "if (!(a <= b) &&"),
        ("comparison", "a > 0.0"),
        ("comparison", "b != 2.0"),
        ("boolean", "if ((a < b) &&"),
        ("boolean", "a >= 0.0 && b == 2.0"),
        ("boolean", "if (!(a < b) || a >= 0.0"),
        ("bitwise", "return flags & 1u;"),
        ("bitwise", "flags &= 4u;"),
        ("constant", "flags |= 5u;"),
        ("constant", "K = 2.5;"),
        ("constant", "b == 3.0"),
        ("sign", "out[1] = a / b;"),
        ("sign", "out[0] = -(a*b - K);"),
        ("statement", "    ;\n    out[1]"),
        ("statement", "    ;\n    return"),
    ]
    for op, fragment in expect:
        assert any(o == op and fragment in t for o, t in muts), (op, fragment)
    for o, t in muts:  # comments, strings, directives and Jinja tags are left alone
        assert "/* a comment: a + b, x < y */" in t and ('"x - y"' in t or o == "statement")
        assert "#define TWICE(x) (2 * (x))" in t and "{{ a + b }}" in t and "<math.h>" in t
    # negating a zero changes nothing; negating anything else does
    assert "sign" not in {op for op, _ in _mutants("x = 0u;\ny = 0.0f;\n")}
    assert ("sign", "x = -(1u);\n") in _mutants("x = 1u;\n")
    # declarations and returns are not deleted (they would not build, or not be a statement)
    assert not any("uint32_t flags" not in t for o, t in muts if o == "statement")
    assert not any(re.search(r"^\s*;\s*\}\s*$", t, re.M) and "return" not in t for _, t in muts)


def test_python_mutants_cover_every_operator():
    src = (
        "def f(a, b):\n    c = a + b\n    if a < b and not c:\n        return -a\n"
        "    g(c)\n    return 2\n"
    )
    got = {(s.operator, s.apply(src)) for s in python_operators.sites(src)}
    expect = [
        ("arithmetic", "c = a - b"),
        ("comparison", "if a <= b"),
        ("boolean", "a < b or"),
        ("boolean", "and  c:"),
        ("constant", "return 3"),
        ("sign", "return +a"),
        ("statement", "    pass\n    if"),
        ("statement", "    pass\n    return 2"),
    ]
    for op, fragment in expect:
        assert any(o == op and fragment in t for o, t in got), (op, fragment)
    for _, t in got:
        compile(t, "<mutant>", "exec")


def _site(path, operator, fragment):
    text = (ROOT / path).read_text()
    sites = python_operators.sites(text) if path.endswith(".py") else c_operators.sites(text)
    return next(s for s in sites if s.operator == operator and fragment in s.describe(text))


def test_a_smoke_campaign_of_three_mutants():
    """In copies of the tree: deleting `*u = state->held;` from law.c.j2 is killed by the test
    that a non-finite input returns the last command (so the copy's tests ran the copy's
    template: the working tree's would pass); the printer's refusal of an unknown operation
    deleted, run against a test of the configuration only, survives; a template that no longer
    compiles is not viable."""
    held = (
        "tests/test_guard_semantics.py::"
        "test_a_non_finite_input_anywhere_returns_the_last_valid_command[asmc]"
    )
    choice = "tests/test_config.py::test_a_bad_choice_is_refused_naming_every_allowed_value"
    template = campaign.Target("templates/law.c.j2", (held,), "template")
    printer = campaign.Target("asmcgen/codegen/printer.py", (choice,), "python")
    text = (ROOT / template.path).read_text()
    broken = c_operators.Site(
        text.index("uint32_t status"),
        text.index("uint32_t status") + 15,
        "uint32_t status status",
        "statement",
    )
    mutants = [
        campaign.Mutant(t, s, 0, "")
        for t, s in (
            (template, _site(template.path, "statement", "*u = state->held; -> ;")),
            (printer, _site(printer.path, "statement", "raise NotImplementedError")),
            (template, broken),
        )
    ]
    report = campaign.run(ROOT, mutants, (), threshold=0.5, jobs=1)
    assert [r.outcome for r in report.results] == ["killed", "survived", "not viable"], [
        (r.outcome, r.detail) for r in report.results
    ]
    assert held in report.results[0].detail
    assert report.score == 0.5 and report.passed
    assert "asmcgen/codegen/printer.py" in report.text().split("survivors:")[1]
    assert (ROOT / template.path).read_text() == text  # the working tree is untouched


def test_a_red_baseline_stops_the_campaign():
    t = campaign.Target("asmcgen/config.py", ("tests/test_config.py::no_such_test",), "python")
    site = python_operators.sites((ROOT / t.path).read_text())[0]
    with pytest.raises(campaign.CampaignError, match="fail without any mutant"):
        campaign.run(ROOT, [campaign.Mutant(t, site, 0, "")], (), threshold=0.5)


def test_settings_name_existing_files_and_tests():
    s = campaign.load_settings()
    assert 0 < s.threshold <= 1 and s.sample >= 120 and s.jobs >= 1
    for t in s.targets:
        assert (ROOT / t.path).is_file(), t.path
        for test in t.tests:
            path, _, name = test.partition("::")
            assert (ROOT / path).is_file(), test
            if name:  # a test named in the file exists there
                assert re.search(rf"^def {re.escape(name)}\(", (ROOT / path).read_text(), re.M), (
                    test
                )
    for d in s.deselect:
        path, name = d.split("::")
        assert re.search(rf"^def {re.escape(name)}\(", (ROOT / path).read_text(), re.M), d


def test_equivalence_markers_name_their_line_operators_and_reason(tmp_path):
    c = (
        "int f(int z) {\n"
        "    /* mutation: equivalent (comparison): at z == 3 both\n"
        "     * branches give 3 */\n"
        "    int r = z < 3 ? z : 3;\n"
        "    r += 1; /* mutation: equivalent (constant, sign): r is never read */\n"
        "    {# mutation: equivalent (statement): a blank line #}\n"
        "\n"
        "    g(r);\n"
        "    return r;\n"
        "}\n"
    )
    assert equivalents.marks(c) == {
        4: [equivalents.Mark(frozenset({"comparison"}), "at z == 3 both branches give 3")],
        5: [equivalents.Mark(frozenset({"constant", "sign"}), "r is never read")],
        8: [equivalents.Mark(frozenset({"statement"}), "a blank line")],
    }
    py = "# mutation: equivalent (constant): only the order\n# of the levels matters\nA = 9\n"
    a10 = py.replace("A = 9", "A = 10")
    assert equivalents.reason(py, 3, "constant", a10) == "only the order of the levels matters"
    assert equivalents.reason(py, 3, "sign", a10) is None  # another operator on that line
    assert equivalents.reason(py, 1, "constant", a10) is None  # the comment's own line
    # narrowed to one declaration of several
    decl = '/* mutation: equivalent (constant at "b[4]"): b[4] is never read */\n'
    decl += "double a[4] = {0}, b[4] = {0};\n"
    assert equivalents.reason(decl, 2, "constant", decl.replace("b[4]", "b[5]"))
    assert not equivalents.reason(decl, 2, "constant", decl.replace("a[4]", "a[5]"))
    assert not equivalents.reason(decl, 2, "constant", decl.replace("b[4] = {0}", "b[4] = {1}"))
    # a marked mutant is drawn into the sample like any other, carrying its reason
    (tmp_path / "m.py").write_text(py + "B = 2\n")
    target = campaign.Target("m.py", (), "python")
    drawn = campaign.sample(tmp_path, [target], 100, seed=0)
    assert {m.line for m in drawn} == {3, 4}
    for m in drawn:
        marked = m.line == 3 and m.site.operator == "constant"
        assert m.equivalent == ("only the order of the levels matters" if marked else None)


def _result(outcome):
    t = campaign.Target("f.c", (), "firmware")
    return campaign.Result(
        campaign.Mutant(t, c_operators.Site(0, 1, "", "sign"), 1, ""), outcome, 0
    )


def test_equivalents_count_apart_and_within_their_share():
    runs = ["killed"] * 18 + ["survived", "equivalent"]
    report = campaign.Report([_result(o) for o in runs], 0, threshold=0.9, max_equivalent=0.05)
    assert report.score == 18 / 19 and len(report.equivalent) == 1 and report.passed
    assert report.per_file["f.c"] == (18, 1, 0, 1)
    assert "equivalent (marked in the source)" in report.text()
    over = campaign.Report(
        [_result(o) for o in runs + ["equivalent"]], 0, threshold=0.9, max_equivalent=0.05
    )
    assert over.score == 18 / 19 and not over.passed and "FAILED" in over.text()


def test_ctrl_c_in_the_baseline_stops_its_tests_and_removes_the_copies(tmp_path):
    """The baseline's pytest runs in a session of its own (so that a time-out kills all it
    started): a Ctrl-C must reach it through the campaign, which then says so in one line."""
    import os
    import signal
    import subprocess
    import sys
    import time

    env = {**os.environ, "PYTHONPATH": str(ROOT), "TMPDIR": str(tmp_path)}
    cmd = [
        sys.executable,
        "-m",
        "asmcgen.mutation",
        "--files",
        "firmware_stub/motorboard.c",
        "--files",
        "firmware_stub/motorboard.c",
        "--sample",
        "1",
        "--jobs",
        "1",
    ]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    first = proc.stdout.readline()  # the same file twice counts once
    assert first.startswith("1 mutants of 1 files"), first
    assert proc.stdout.readline().startswith("baseline:")
    time.sleep(2)  # its pytest is running now
    children = subprocess.run(
        ["pgrep", "-f", f"{tmp_path}.*pytest"], capture_output=True, text=True
    ).stdout.split()
    assert children, "the baseline's pytest did not start"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert (proc.returncode, err) == (130, "asmcgen.mutation: interrupted\n")
    time.sleep(0.5)
    for pid in children:  # gone, or a zombie that this machine's init has not reaped yet
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        assert state == "Z", f"a test run outlived the campaign ({pid}: state {state})"
    assert list(tmp_path.iterdir()) == []  # no copy left

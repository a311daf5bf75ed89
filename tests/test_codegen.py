"""Generated files: fresh, reproducible, stamped, with exactly the public C API, and clean C."""

import os
import re
import shutil
import subprocess
import sys

import casadi as ca
import pytest

from asmcgen import __version__, laws, pipeline
from asmcgen import config as cfgmod
from asmcgen.build import cdef_from_header
from asmcgen.codegen import render as rendermod
from asmcgen.errors import UserError

from conftest import ROOT, make_config, run_cli

COMMITTED = ROOT / "generated" / "asmc"


@pytest.mark.parametrize("shipped", pipeline.shipped_configs())
def test_committed_generated_code_is_fresh(shipped):
    cfg = laws.load_config(cfgmod.shipped_config_path(shipped))
    assert cfg.name == shipped
    _, files = pipeline.generate(cfg)
    diff = rendermod.stale_diff(files, ROOT / "generated" / shipped)
    assert not diff, f"generated/{shipped} is stale; refresh it with `make generate`:\n" + diff


def test_generate_check_reports_a_stale_copy_with_a_diff(tmp_path):
    shutil.copytree(COMMITTED, tmp_path / "asmc")
    ok = run_cli("generate", "--check", "-o", tmp_path)
    assert ok.returncode == 0, ok.stderr
    c = tmp_path / "asmc" / "asmc.c"
    subprocess.run(
        ["make", "-C", str(tmp_path / "asmc"), "CC=gcc"], check=True, capture_output=True
    )  # build products in place are not generated files
    assert run_cli("generate", "--check", "-o", tmp_path).returncode == 0
    c.write_text(c.read_text().replace("k1 = 1000.0", "k1 = 999.0"))
    stale = run_cli("generate", "--check", "-o", tmp_path)
    assert stale.returncode == 1
    assert "-static const asmc_real asmc_k1 = 999.0;" in stale.stdout
    assert "+static const asmc_real asmc_k1 = 1000.0;" in stale.stdout
    assert "stale" in stale.stderr


def test_generate_writes_name_folder_and_is_byte_identical_across_processes(tmp_path):
    """Twice, from different working directories and hash seeds: identical bytes."""
    outs = []
    for i, seed in enumerate(("0", "12345")):
        out = tmp_path / f"run{i}"
        cwd = tmp_path / f"cwd{i}"
        cwd.mkdir()
        env = dict(os.environ, PYTHONHASHSEED=seed, LC_ALL="C")
        proc = subprocess.run(
            [sys.executable, "-m", "asmcgen.cli", "generate", "-o", str(out)],
            capture_output=True,
            text=True,
            cwd=cwd,
            env=env,
        )
        assert proc.returncode == 0, proc.stderr
        outs.append({p.name: p.read_bytes() for p in (out / "asmc").iterdir()})
    assert sorted(outs[0]) == [
        "CMakeLists.txt",
        "Makefile",
        "asmc.c",
        "asmc.h",
        "toolchain-ardrone2.cmake",
    ]
    assert outs[0] == outs[1]
    assert outs[0]["asmc.c"] == (COMMITTED / "asmc.c").read_bytes()


def _toml(table: dict, reverse: bool) -> str:
    """TOML text of a parsed configuration, keys and tables in reversed order if `reverse`."""

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)

    order = (lambda items: list(items)[::-1]) if reverse else list
    flat = [f"{k} = {value(v)}" for k, v in order(table.items()) if not isinstance(v, dict)]
    tables = [
        f"[{k}]\n" + "\n".join(f"{kk} = {value(vv)}" for kk, vv in order(v.items()))
        for k, v in order(table.items())
        if isinstance(v, dict)
    ]
    return "\n".join(flat) + "\n\n" + "\n\n".join(tables) + "\n"


@pytest.mark.parametrize("shipped", pipeline.shipped_configs())
def test_generation_is_deterministic(tmp_path, shipped):
    """Byte-identical output whatever the working directory, locale, hash seed, time zone, the
    file's path and the order of its keys and tables."""
    raw = cfgmod.read_toml(cfgmod.shipped_config_path(shipped))
    outs = []
    for i, (seed, locale, tz, reverse) in enumerate(
        (("0", "C", "UTC", False), ("4242", "C.UTF-8", "Asia/Tokyo", True))
    ):
        cwd = tmp_path / f"cwd{i}" / "deeper"
        cwd.mkdir(parents=True)
        path = cwd / f"copy{i}.toml"
        path.write_text(_toml(raw, reverse))
        env = dict(os.environ, PYTHONHASHSEED=seed, LC_ALL=locale, TZ=tz)
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "asmcgen.cli",
                "generate",
                str(path),
                "-o",
                str(tmp_path / f"out{i}"),
            ],
            capture_output=True,
            text=True,
            cwd=cwd,
            env=env,
        )
        assert proc.returncode == 0, proc.stderr
        outs.append({p.name: p.read_bytes() for p in (tmp_path / f"out{i}" / shipped).iterdir()})
    assert outs[0] == outs[1]
    assert outs[0] == {
        p.name: p.read_bytes()
        for p in (ROOT / "generated" / shipped).iterdir()
        if p.name in outs[0]
    }


def test_every_file_is_stamped_and_has_no_timestamp(default_config):
    _, files = pipeline.generate(default_config)
    for name, text in files.items():
        head = "\n".join(text.splitlines()[:4])
        assert f"asmcgen {__version__}" in head, name
        assert f"CasADi {ca.__version__}" in head, name
        assert default_config.sha256() in head, name
        assert not re.search(r"\b20\d\d-\d\d-\d\d\b|\d\d:\d\d:\d\d", text), name


def test_config_hash_depends_on_values_not_on_file(tmp_path, default_config):
    copy = tmp_path / "elsewhere.toml"
    copy.write_text("# a comment\n" + rendermod.Path(default_config.source).read_text())
    assert laws.load_config(copy).sha256() == default_config.sha256()
    assert make_config(**{"asmc.k": [1000, 20, 20, 999]}).sha256() != default_config.sha256()


def _declarations(header: str) -> str:
    text = re.sub(r"/\*.*?\*/", "", header, flags=re.S)
    return re.sub(r"\s+", " ", text).strip()


def test_public_c_api_is_exactly_the_specified_one():
    header = (COMMITTED / "asmc.h").read_text()
    decl = _declarations(header)
    expected = [
        "#include <stdint.h>",
        "typedef double asmc_real;",
        "#define ASMC_SAMPLE_TIME 0.001",
        "typedef struct { asmc_real z; asmc_real phi; asmc_real theta; asmc_real psi; "
        "asmc_real dz; asmc_real dphi; asmc_real dtheta; asmc_real dpsi; } asmc_measurement;",
        "typedef struct { asmc_real z; asmc_real phi; asmc_real theta; asmc_real psi; "
        "asmc_real dz; asmc_real dphi; asmc_real dtheta; asmc_real dpsi; asmc_real ddz; "
        "asmc_real ddphi; asmc_real ddtheta; asmc_real ddpsi; } asmc_reference;",
        "typedef struct { asmc_real U1; asmc_real U2; asmc_real U3; asmc_real U4; } asmc_command;",
        "typedef struct { asmc_real beta[8]; asmc_real delta[4]; asmc_command held; } asmc_state;",
        "#define ASMC_STATUS_OK 0u",
        "#define ASMC_STATUS_NONFINITE 1u",
        "#define ASMC_STATUS_TILT_FLOOR 2u",
        "#define ASMC_STATUS_SATURATED 4u",
        "void asmc_initialize(asmc_state *state);",
        "uint32_t asmc_step(asmc_state *state, const asmc_measurement *y, "
        "const asmc_reference *ref, asmc_command *u);",
    ]
    for item in expected:
        assert item in decl, item
    # Nothing else is exported: exactly two functions.
    assert re.findall(r"(\w+)\s*\(", cdef_from_header(header)) == ["asmc_initialize", "asmc_step"]


def test_name_prefixes_every_symbol_and_file(tmp_path):
    cfg = make_config(name="quad7", precision="float")
    _, files = pipeline.generate(cfg)
    assert sorted(files) == [
        "CMakeLists.txt",
        "Makefile",
        "quad7.c",
        "quad7.h",
        "toolchain-ardrone2.cmake",
    ]
    assert "add_library(quad7 STATIC quad7.c)" in files["CMakeLists.txt"]
    h = files["quad7.h"]
    assert "typedef float quad7_real;" in h and "QUAD7_SAMPLE_TIME 0.001f" in h
    assert "uint32_t quad7_step(quad7_state *state" in h
    assert "asmc_" not in files["quad7.c"] and "ASMC" not in h


def test_generated_c_cites_the_paper_equations():
    c = (COMMITTED / "asmc.c").read_text()
    for eq in ("(17)", "(18)", "(19)", "(28)", "(29)", "(30)", "(39)", "(40)", "(41)", "(42)"):
        assert f"eq. {eq}" in c, eq


@pytest.mark.parametrize("precision", ["double", "float"])
def test_generated_makefile_builds_the_library_with_werror(tmp_path, precision):
    cfg = make_config(precision=precision)
    _, files = pipeline.generate(cfg)
    rendermod.write_atomically(files, tmp_path / "asmc")
    proc = subprocess.run(
        ["make", "-C", str(tmp_path / "asmc"), "CC=gcc", "libasmc.a", "libasmc.so"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "-Wdouble-promotion" in proc.stdout and "-Werror" in proc.stdout
    assert (tmp_path / "asmc" / "libasmc.a").is_file()


def test_float_build_uses_float_math_only():
    _, files = pipeline.generate(make_config(precision="float"))
    c = re.sub(r"/\*.*?\*/", "", files["asmc.c"], flags=re.S)
    assert "cosf(y->phi)" in c and "fabsf(s1)" in c and "asmc_min(1.0f" in c
    assert re.search(r"\b(cos|sin|fabs|fmin|fmax)\(", c) is None
    assert re.search(r"(?<![\w.])\d+\.\d+(?:e[-+]?\d+)?(?![\d.f])", c) is None


def test_failed_write_leaves_existing_output_untouched(tmp_path, monkeypatch):
    target = tmp_path / "asmc"
    rendermod.write_atomically({"a.c": "old\n"}, target)
    real_write = rendermod.Path.write_text
    calls = []

    def failing(self, *a, **k):
        calls.append(self.name)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real_write(self, *a, **k)

    monkeypatch.setattr(rendermod.Path, "write_text", failing)
    with pytest.raises(UserError, match="No space left"):
        rendermod.write_atomically({"a.c": "new\n", "b.c": "new\n"}, target)
    # No temporary left behind; the writers' lock file stays.
    assert sorted(p.name for p in tmp_path.iterdir()) == [".asmc.lock", "asmc"]
    assert (target / "a.c").read_text() == "old\n" and not (target / "b.c").exists()


@pytest.mark.parametrize("precision,libm", [("double", {"cos"}), ("float", {"cosf"})])
def test_object_needs_only_libm_and_has_no_mutable_globals(tmp_path, precision, libm):
    """Allocation-free and instance-safe: the object file calls nothing but libm (no malloc, no
    I/O) and defines no writable data (no .data or .bss symbols)."""
    _, files = pipeline.generate(make_config(precision=precision))
    rendermod.write_atomically(files, tmp_path / "asmc")
    subprocess.run(
        ["make", "-C", str(tmp_path / "asmc"), "CC=gcc", "asmc.o"], check=True, capture_output=True
    )
    obj = str(tmp_path / "asmc" / "asmc.o")
    undefined = subprocess.run(["nm", "-u", obj], capture_output=True, text=True, check=True)
    needed = {line.split()[-1] for line in undefined.stdout.splitlines()}
    assert needed <= libm and needed, needed  # gcc may inline some of them (fabs)
    defined = subprocess.run(["nm", obj], capture_output=True, text=True, check=True).stdout
    kinds = {line.split()[-2] for line in defined.splitlines() if len(line.split()) == 3}
    assert kinds <= {"T", "t", "r", "R"}, defined  # code and read-only constants only

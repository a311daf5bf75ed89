"""The command line's error boundary: every failure a user or the machine can cause is one line
and status 2, refused before any work and with nothing written; a bug keeps its traceback, exits
with status 1 and asks for a report; a reader that goes away (`| head`) is not an error."""

import os
import signal
import stat
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from asmcgen import cli, laws
from asmcgen.errors import UserError

from conftest import ROOT


def _refused(capsys, argv, needle, nothing_at=()):
    """`asmcgen ARGV` refuses: status 2, one line naming `needle`, no traceback, no output
    file. argparse's refusals end in SystemExit(2), the others return 2."""
    try:
        status = cli.main([str(a) for a in argv])
    except SystemExit as exc:
        status = exc.code
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert status == 2, captured.err
    assert len(lines) == 1 and needle in lines[0], captured.err
    assert "Traceback" not in captured.err and captured.out == ""
    for path in nothing_at:
        assert not os.path.exists(path), path


def test_paper_to_an_unwritable_place_is_refused_before_the_study(capsys, monkeypatch):
    from asmcgen import study

    monkeypatch.setattr(study, "fly", lambda *a, **k: pytest.fail("the study ran"))
    _refused(capsys, ["paper", "-o", "/proc/x"], "/proc/x: cannot write there")


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["--out", "/proc/x.npz"], "/proc/x.npz: cannot write there"),
        (["--out", "{tmp}"], "expected a file name ending in .npz"),
        (["--out", "{tmp}/results"], "expected a file name ending in .npz"),
        (["--out", "{tmp}/r.npz", "--plots", "{tmp}/r.npz"], "the same path as --out"),
        (["--duration", "inf"], "--duration"),
        (["--duration", "0.5"], "--duration"),
        (["--duration", "nan"], "--duration"),
        (["--seed", "-1"], "argument --seed"),
        (["--scheduler", "not a url"], "--scheduler"),
        (["--scheduler", "tcp://127.0.0.1:99999"], "--scheduler"),
    ],
)
def test_montecarlo_arguments_are_refused_before_the_campaign(
    tmp_path, capsys, monkeypatch, argv, needle
):
    from asmcgen import montecarlo

    monkeypatch.setattr(montecarlo, "run", lambda *a, **k: pytest.fail("the campaign ran"))
    monkeypatch.chdir(tmp_path)
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    before = sorted(os.listdir(tmp_path))
    _refused(capsys, ["montecarlo", *argv], needle)
    assert sorted(os.listdir(tmp_path)) == before


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["sil", "--seed", "-1"], "argument --seed"),
        (["fuzz", "--seed", "x"], "argument --seed"),
        (["deploy", "--ftp-port", "70000"], "argument --ftp-port"),
        (["deploy", "--telnet-port", "0"], "argument --telnet-port"),
        (["generate", "--no-such-option"], "unrecognized arguments"),
        # an abbreviation is a typo, not a shorthand: `--run` is not read as `--runs`
        (["montecarlo", "--run", "3"], "unrecognized arguments: --run"),
        (["sil", "--plan", "rigid"], "unrecognized arguments: --plan"),
    ],
)
def test_bad_arguments_are_one_line(capsys, argv, needle):
    _refused(capsys, argv, needle)


def test_bench_json_to_an_unwritable_place_or_a_folder_is_refused_first(
    tmp_path, capsys, monkeypatch
):
    from asmcgen import benchmarks

    monkeypatch.setattr(benchmarks, "run", lambda *a, **k: pytest.fail("the benchmark ran"))
    _refused(capsys, ["bench", "--json", "/proc/x.json"], "/proc/x.json: cannot write there")
    _refused(capsys, ["bench", "--json", tmp_path], "is a folder")
    _refused(capsys, ["bench", "--json", tmp_path / "typo" / "b.json"], "no folder")
    assert not (tmp_path / "typo").exists()


def test_a_result_file_is_never_given_folders_that_do_not_exist(tmp_path):
    from asmcgen.atomic import write_file

    with pytest.raises(UserError, match="no folder"):
        write_file(tmp_path / "a" / "b" / "r.json", "{}")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kind", ["file", "symlink"])
def test_generate_over_a_file_or_a_link_is_refused_and_keeps_it(tmp_path, capsys, kind):
    target = tmp_path / "asmc"
    if kind == "file":
        target.write_text("notes\n")
    else:
        target.symlink_to(tmp_path)
    _refused(capsys, ["generate", "-o", tmp_path], f"{target}: is a")
    assert target.is_symlink() if kind == "symlink" else target.read_text() == "notes\n"
    assert sorted(os.listdir(tmp_path)) == ["asmc"]


def test_generate_over_a_users_folder_of_the_same_name_is_refused_and_keeps_it(tmp_path, capsys):
    """PARENT/<name> is the generated code's own folder only when it holds that code (a file
    with asmcgen's stamp): a folder of the user's that the configuration's name matches is
    refused; an earlier copy, with the products of its Makefile, is replaced."""
    mine = tmp_path / "asmc"
    (mine / "docs").mkdir(parents=True)
    (mine / "thesis.tex").write_text("precious\n")
    _refused(capsys, ["generate", "-o", tmp_path], "holds files but no code asmcgen generated")
    assert (mine / "thesis.tex").read_text() == "precious\n"
    ours = tmp_path / "ours"
    assert cli.main(["generate", "-o", str(ours)]) == 0
    (ours / "asmc" / "asmc.o").write_bytes(b"\x7fELF")  # what its Makefile builds
    assert cli.main(["generate", "-o", str(ours)]) == 0
    assert not (ours / "asmc" / "asmc.o").exists()


def test_an_os_error_is_one_line(tmp_path, capsys, monkeypatch):
    """An OSError that escapes a command (here: the disk fills up) is the machine's, not a bug."""

    def full(*a, **k):
        raise OSError(28, "No space left on device", str(tmp_path / "x"))

    monkeypatch.setattr(cli, "write_atomically", full)
    monkeypatch.setattr(cli, "check_folder_target", lambda p: None)
    _refused(capsys, ["generate", "-o", tmp_path], "No space left on device")


def test_a_bug_keeps_its_traceback_exits_1_and_asks_for_a_report(capsys, monkeypatch):
    def internal_error(*a, **k):
        return {}["a key that is not there"]  # an internal error, not the user's

    monkeypatch.setattr(laws, "load_config", internal_error)
    status = cli.main(["generate", "-o", "/nonexistent"])
    err = capsys.readouterr().err
    assert status == 1
    assert "Traceback (most recent call last)" in err and "KeyError" in err
    assert "internal error" in err and "report" in err.strip().splitlines()[-1]


def test_a_reader_that_goes_away_is_not_an_error(tmp_path):
    """`asmcgen generate | head -c 0`: the pipe closes before the first line is written."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "asmcgen", "generate", "-o", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    proc.stdout.close()  # the reader is gone before anything is printed
    err = proc.stderr.read().decode()
    status = proc.wait(timeout=120)
    assert err == "" and status == 141, (status, err)
    assert (tmp_path / "asmc" / "asmc.c").is_file()  # the work itself was done


# --- external tools ----------------------------------------------------------------------------


def _fake_tool(folder, name, body):
    folder.mkdir(exist_ok=True)
    path = folder / name
    path.write_text(f"#!/bin/sh\n{body}\n")
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


@pytest.mark.parametrize(
    "body,needle",
    [
        ("exit 1", "qemu-arm exited with status 1"),
        ("exec sleep 600", "qemu-arm (checking that it runs): no answer within 2 s"),
    ],
)
def test_a_failing_or_hanging_qemu_is_one_line_in_bounded_time_and_nothing_is_built(
    tmp_path, capsys, monkeypatch, body, needle
):
    import time

    fake = tmp_path / "bin"
    _fake_tool(fake, "qemu-arm", body)
    monkeypatch.setenv("PATH", f"{fake}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv("ASMCGEN_TOOL_TIMEOUT", "2")
    start = time.monotonic()
    _refused(capsys, ["build", "-o", tmp_path / "out"], needle, [tmp_path / "out"])
    assert time.monotonic() - start < 20


def test_build_without_qemu_is_refused_before_writing(tmp_path, capsys, monkeypatch):
    """PATH holds the ARM compiler but no qemu-arm."""
    import shutil

    fake = tmp_path / "bin"
    fake.mkdir()
    os.symlink(shutil.which("arm-linux-gnueabihf-gcc"), fake / "arm-linux-gnueabihf-gcc")
    monkeypatch.setenv("PATH", str(fake))
    _refused(capsys, ["build", "-o", tmp_path / "out"], "qemu-arm not found", [tmp_path / "out"])


def test_a_failing_compiler_is_one_line_naming_it_and_its_status(tmp_path, capsys, monkeypatch):
    fake = tmp_path / "bin"
    _fake_tool(fake, "gcc", "echo 'gcc: fatal error: out of memory' >&2; exit 4")
    monkeypatch.setenv("PATH", f"{fake}{os.pathsep}{os.environ['PATH']}")
    _refused(capsys, ["sil", "--samples", "1"], "gcc exited with status 4")


def test_build_into_a_path_with_a_space_works_and_writes_nothing_in_the_package(tmp_path):
    from asmcgen.firmware import firmware_dir

    before = sorted(p.relative_to(firmware_dir()) for p in firmware_dir().rglob("*"))
    out = tmp_path / "my build"
    proc = subprocess.run(
        [sys.executable, "-m", "asmcgen", "build", "--target", "host", "-o", str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert proc.returncode == 0, proc.stderr
    assert (out / "host" / "asmc-firmware").is_file()
    assert subprocess.run(
        [str(out / "host" / "asmc-firmware"), "--help"], capture_output=True
    ).returncode in (0, 1, 2)
    assert sorted(p.relative_to(firmware_dir()) for p in firmware_dir().rglob("*")) == before


def test_a_tool_that_hangs_is_stopped_with_its_children(tmp_path):
    """The time limit stops the tool's whole process group: a child holding the pipes (make's
    gcc) would otherwise keep the call waiting."""
    import time

    from asmcgen import tools
    from asmcgen.errors import ToolError

    marker = tmp_path / "child.pid"
    start = time.monotonic()
    with pytest.raises(ToolError, match=r"sh \(a test\): no answer within 1 s"):
        tools.run(["sh", "-c", f"sleep 60 & echo $! > {marker}; wait"], timeout=1, what="a test")
    assert time.monotonic() - start < 10
    child = int(marker.read_text())
    time.sleep(0.2)
    assert not _running(child)


def _running(pid):
    """Alive and not a zombie (a killed orphan may wait for a reaper that never comes)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_frame_tool_that_stops_answering_is_stopped_and_reported():
    """`asmcgen pil` reads each frame of the firmware under qemu-arm with this deadline."""
    import time

    from asmcgen import tools
    from asmcgen.errors import ToolError

    proc = tools.start(["sleep", "60"], "a silent firmware")
    start = time.monotonic()
    with pytest.raises(ToolError, match="no answer within 1 s"):
        tools.read_exactly(proc, 16, "a silent firmware", timeout=1)
    assert proc.poll() is not None and time.monotonic() - start < 10
    proc = tools.start(["sh", "-c", "echo bad frame >&2; exit 3"], "a failing firmware")
    assert tools.read_exactly(proc, 16, timeout=10) == b""
    err = tools.stopped(proc, "a failing firmware")
    assert "sh exited with status 3 (a failing firmware): bad frame" in str(err)


# Modules that manage a long-running child themselves, and why; each must still stop it.
OWN_CHILDREN = {
    "tools.py": "the runner itself",
    "vdrone/emulator.py": "the firmware flies for the whole scenario, served over a socket pair "
    "and pseudo-terminals; killed after hang_timeout s without a system call, and always at the "
    "end of the flight",
    "mutation/campaign.py": "pytest runs of mutated copies in worker threads, each in its own "
    "process group with a time limit; a Ctrl-C of the campaign kills every live group",
}
_STARTS = ("subprocess.", "import subprocess", "os.system(", "os.popen(", "os.spawn", "os.exec")


def test_every_external_tool_goes_through_the_timeout_runner():
    import re

    package = ROOT / "asmcgen"
    outside = []
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package).as_posix()
        text = path.read_text()
        if rel in OWN_CHILDREN:
            if rel != "tools.py":
                assert re.search(r"\.kill\(|killpg\(", text), f"{rel}: no kill path"
                assert "timeout" in text, f"{rel}: no time limit"
            continue
        outside += [
            f"{rel}:{n}: {line.strip()}"
            for n, line in enumerate(text.splitlines(), 1)
            if any(s in line for s in _STARTS)
        ]
    assert outside == [], "\n".join(outside)


# --- option values, for every command -----------------------------------------------------------

_HEAVY = (
    ("asmcgen.montecarlo", "run"),
    ("asmcgen.study", "fly"),
    ("asmcgen.benchmarks", "run"),
    ("asmcgen.fuzzing", "run"),
    ("asmcgen.firmware", "build"),
    ("asmcgen.tune", "tune"),
    ("asmcgen.pipeline", "c_controller"),
    ("asmcgen.vdrone.report", "run"),
    ("asmcgen.deploy", "upload"),
)


@pytest.fixture
def no_work(monkeypatch):
    """Every command's work fails the test: a refusal must come before it."""
    import importlib

    for module, name in _HEAVY:
        monkeypatch.setattr(
            importlib.import_module(module), name, lambda *a, **k: pytest.fail("the work ran")
        )


TOML = str(ROOT / "asmcgen" / "configs" / "asmc.toml")
BIG = str(2**70)


@pytest.mark.parametrize(
    "argv,needle",
    [
        (["sil", "--samples", "0"], "argument --samples"),
        (["sil", "--samples", "-3"], "argument --samples"),
        (["sil", "--samples", "1e12"], "argument --samples"),
        (["sil", "--samples", 10**12], "argument --samples"),
        (["sil", "--seed", BIG], "argument --seed"),
        (["sil", "--scenario", ""], "--scenario"),
        (["sil", ""], "argument config: expected a path"),
        (["simulate", "-o", ""], "argument -o/--output"),
        (["simulate", "--scenario", "nope"], "--scenario nope: unknown"),
        (["generate", "-o", ""], "argument -o/--output"),
        (["generate", ""], "argument config"),
        (["tune", TOML, "-o", ""], "argument -o/--output"),
        (["tune", "", "-o", "x.toml"], "argument input"),
        (["paper", "-o", ""], "argument -o/--output"),
        (["paper", "-o", "."], "names the folder itself"),
        (["paper", "-o", ".."], "names the folder itself"),
        (["paper", "-o", "/"], "names the folder itself"),
        (["paper", "--seed", BIG], "argument --seed"),
        (["paper", "--plant", "nope"], "argument --plant"),
        (["simulate", "-o", "."], "names the folder itself"),
        (["montecarlo", "--runs", "0"], "argument --runs"),
        (["montecarlo", "--runs", 10**12], "argument --runs"),
        (["montecarlo", "--workers", "0"], "argument --workers"),
        (["montecarlo", "--workers", 10**6], "argument --workers"),
        (["montecarlo", "--substeps", "0"], "argument --substeps"),
        (["montecarlo", "--substeps", 10**9], "argument --substeps"),
        (["montecarlo", "--seed", BIG], "argument --seed"),
        (["montecarlo", "--spread", "2"], "--spread"),
        (["montecarlo", "--spread", "1"], "--spread"),
        (["montecarlo", "--spread", "-0.1"], "--spread"),
        (["montecarlo", "--spread", "nan"], "--spread"),
        (["montecarlo", "--duration", "-1"], "--duration"),
        (["montecarlo", "--duration", "1e400"], "--duration"),
        (["montecarlo", "--duration", "1e9"], "--duration"),
        (["montecarlo", "--out", ""], "argument --out"),
        (["montecarlo", "--plots", ""], "argument --plots"),
        (["montecarlo", "--plots", "."], "names the folder itself"),
        (["montecarlo", "--scheduler", ""], "--scheduler"),
        (["montecarlo", "--simd", "mmx"], "--simd 'mmx'"),
        (["montecarlo", "--perturb", ""], "--perturb : '' is not a perturbable parameter"),
        (["montecarlo", "--perturb", "m,mass"], "'mass' is not a perturbable parameter"),
        (["montecarlo", "--perturb", "Jx,Jx"], "named twice"),
        (["bench", "--json", ""], "argument --json"),
        (["bench", TOML, "--json", TOML], "the same file as the input"),
        (["fuzz", "--iterations", "0"], "argument --iterations"),
        (["fuzz", "--iterations", BIG], "argument --iterations"),
        (["fuzz", "--seed", BIG], "argument --seed"),
        (["build", "-o", ""], "argument -o/--output"),
        (["build", "--target", "nope"], "argument --target"),
        (["pil", "--scenario", "nope"], "--scenario nope: unknown"),
        (["pil", "--target", "host"], "argument --target"),
        (["vdrone", "-o", ""], "argument -o/--output"),
        (["vdrone", "--scenario", "nope"], "argument --scenario"),
        (["deploy", "--binary", ""], "argument --binary"),
        (["deploy", "--host", ""], "argument --host"),
        (["deploy", "--host", "a b"], "argument --host"),
        (["deploy", "--ftp-port", "-1"], "argument --ftp-port"),
        (["deploy", "--telnet-port", BIG], "argument --telnet-port"),
    ],
)
def test_every_command_refuses_a_bad_option_value_in_one_line(
    tmp_path, capsys, monkeypatch, no_work, argv, needle
):
    monkeypatch.chdir(tmp_path)
    _refused(capsys, argv, needle)
    assert os.listdir(tmp_path) == []


@pytest.fixture
def read_only(tmp_path):
    """A folder in which no file can be created, even by root (the immutable flag then)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    immutable = False
    try:
        (folder / "probe").touch()
    except OSError:
        pass
    else:
        (folder / "probe").unlink()
        immutable = (
            subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode == 0
        )
        if not immutable:
            pytest.skip("no way to make a read-only folder here")
    yield folder
    if immutable:
        subprocess.run(["chattr", "-i", str(folder)], check=True)
    folder.chmod(0o755)


def _output_argvs(where):
    """Every command that writes, pointed at `where` (a folder path for folder outputs, a file
    name derived from it for file outputs)."""
    return [
        ["generate", "-o", where],
        ["simulate", "-o", where],
        ["paper", "-o", where],
        ["build", "-o", where],
        ["tune", TOML, "-o", f"{where}.toml" if not where.endswith("/") else where],
        ["montecarlo", "--out", f"{where}.npz"],
        ["bench", "--json", f"{where}.json"],
        ["vdrone", "-o", where],
    ]


@pytest.mark.parametrize("k", range(8))
def test_a_read_only_parent_folder_is_refused_before_any_work(
    read_only, capsys, no_work, monkeypatch, k
):
    monkeypatch.setattr("asmcgen.pipeline.generate", lambda *a, **k: pytest.fail("the work ran"))
    argv = _output_argvs(str(read_only / "out"))[k]
    # vdrone checks its folder first with access(2): "not writable" where that tells
    _refused(capsys, argv, "writ" if argv[0] == "vdrone" else "cannot write there")
    assert os.listdir(read_only) == []


@pytest.mark.parametrize("k", range(8))
def test_a_dangling_symlink_as_output_is_refused_and_kept(
    tmp_path, capsys, no_work, monkeypatch, k
):
    monkeypatch.setattr("asmcgen.pipeline.generate", lambda *a, **k: pytest.fail("the work ran"))
    argv = _output_argvs(str(tmp_path / "out"))[k]
    # generate and build write into OUTPUT/<name>: the link is that entry
    link = {0: tmp_path / "out" / "asmc", 3: tmp_path / "out" / "ardrone2"}.get(k, Path(argv[-1]))
    link.parent.mkdir(exist_ok=True)
    link.symlink_to(tmp_path / "nowhere")
    _refused(capsys, argv, "symbolic link")
    assert link.is_symlink() and not (tmp_path / "nowhere").exists()


@pytest.mark.parametrize(
    "argv",
    [["generate", "{d}"], ["sil", "{d}"], ["tune", "{d}", "-o", "{t}/x.toml"], ["paper", "{d}"]],
)
def test_a_config_that_is_a_folder_is_one_line(tmp_path, capsys, no_work, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cfg").mkdir()
    argv = [a.format(d=tmp_path / "cfg", t=tmp_path) for a in argv]
    _refused(capsys, argv, "is a directory, not a configuration file", [tmp_path / "x.toml"])


# --- tune -o -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "make_out,needle",
    [
        (lambda d, src: src, "the same file as the input"),
        (lambda d, src: _link(d / "same.toml", src), "symbolic link"),
        (lambda d, src: _mkdir(d / "folder.toml"), "is a folder"),
        (lambda d, src: d / "missing" / "x.toml", "no folder"),
        (lambda d, src: _fifo(d / "fifo.toml"), "not a regular file"),
        (lambda d, src: Path("/proc/x.toml"), "cannot write there"),
    ],
)
def test_tune_output_is_checked_before_tuning(tmp_path, capsys, no_work, make_out, needle):
    src = tmp_path / "in.toml"
    src.write_text((ROOT / "asmcgen" / "configs" / "vehicles" / "f450.toml").read_text())
    before = src.read_text()
    out = make_out(tmp_path, src)
    _refused(capsys, ["tune", src, "-o", out], needle)
    assert src.read_text() == before and not (tmp_path / "missing").exists()


def _link(path, to):
    path.symlink_to(to)
    return path


def _mkdir(path):
    path.mkdir()
    return path


def _fifo(path):
    os.mkfifo(path)
    return path


def test_tune_replaces_an_existing_output_whole_with_the_umask(tmp_path):
    src = ROOT / "asmcgen" / "configs" / "vehicles" / "f450.toml"
    out = tmp_path / "f450-tuned.toml"
    out.write_text("an older tuning\n")
    out.chmod(0o600)
    old = os.umask(0o022)
    try:
        from conftest import run_cli

        proc = run_cli("tune", src, "-o", out)
    finally:
        os.umask(old)
    assert proc.returncode == 0, proc.stderr
    assert laws.load_config(out).name == laws.load_config(ROOT / "asmcgen/configs/f450.toml").name
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o644
    assert sorted(os.listdir(tmp_path)) == ["f450-tuned.toml"]


# --- Ctrl-C and SIGKILL during tune, paper and montecarlo ---------------------------------------

# Each command runs with its work stubbed (the write path is the real one) and every step of
# the step it is signalled in paused by the test hook; the signal goes in as the step is entered.
_STUB = """
import os, sys, time
import numpy as np
from asmcgen import batch, cli, montecarlo, study

def work():
    os.write(2, b"asmcgen-test: enter work\\n")
    time.sleep(float(os.environ.get("TEST_WORK", "0")))

def fly(*a, **k):
    work()
    return type("Study", (), {"runs": ()})()

def write_outputs(st, scenario, plant, seed, results):
    for name in ("report.md", "nominal.csv"):
        (results / name).write_text("new " + name)
    return {}

def run(cfg, c, *a, **k):
    work()
    n = c.runs
    return montecarlo.Results(
        c, np.zeros((n, len(batch.VEHICLE_FIELDS))), np.zeros((n, 3)),
        np.zeros((n, len(batch.OUT_FIELDS))), 0.0, cfg.sha256())

study.fly, study.write_outputs, study.TUNINGS, montecarlo.run = fly, write_outputs, (), run
sys.exit(cli.main(sys.argv[1:]))
"""


def _signalled(argv, step, sig, work=0.0):
    """(whether `sig` landed inside `step`, exit status, stderr without the hook's lines)."""
    from asmcgen import atomic

    env = {
        **os.environ,
        atomic.PAUSE_ENV: f"{step}:120",  # killed there, so the pause never ends on its own
        "TEST_WORK": str(work),
        "PYTHONPATH": str(ROOT),
    }
    proc = subprocess.Popen(
        [sys.executable, "-c", _STUB, *map(str, argv)],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    for line in proc.stderr:
        if line.strip() == f"asmcgen-test: enter {step}":
            break
    else:
        proc.wait()
        pytest.fail(f"never reached {step}")
    proc.send_signal(sig)
    rest = proc.stderr.read()
    status = proc.wait(timeout=60)
    said = [x for x in rest.splitlines() if not x.startswith(("asmcgen-test:", "Monte Carlo:"))]
    return f"leave {step}" not in rest, status, said


def _old_output(tmp_path, command):
    """(argv of `command` writing an output that already exists, that output)."""
    if command == "tune":
        out = tmp_path / "t.toml"
        out.write_text("old\n")
        return ["tune", ROOT / "asmcgen/configs/vehicles/f450.toml", "-o", out], out
    if command == "montecarlo":
        out = tmp_path / "r.npz"
        out.write_text("old\n")
        return ["montecarlo", "--runs", "2", "--workers", "1", "--out", out], out
    out = tmp_path / "paper"
    out.mkdir()
    (out / "report.md").write_text("old\n")
    return ["paper", "-o", out], out


# (command, the step the signal lands in, seconds of stubbed work, the signal)
_INTERRUPTIONS = [
    ("tune", "before-rename", 0, signal.SIGINT),
    ("montecarlo", "work", 120, signal.SIGINT),
    ("montecarlo", "before-rename", 0, signal.SIGINT),
    ("paper", "work", 120, signal.SIGINT),
    ("paper", "before-swap", 0, signal.SIGINT),
    ("tune", "before-rename", 0, signal.SIGKILL),
]


def test_ctrl_c_or_sigkill_mid_run_leaves_the_old_output_whole(tmp_path):
    """Ctrl-C: status 130, one line, the old output as it was, nothing left behind. SIGKILL:
    the old output as it was; the next write removes the temporary. The cases run at once
    (each mostly waits), to keep the suite fast."""
    from concurrent.futures import ThreadPoolExecutor

    from asmcgen import atomic

    folders = [tmp_path / str(k) for k in range(len(_INTERRUPTIONS))]
    setups = []
    for folder, (command, step, work, sig) in zip(folders, _INTERRUPTIONS):
        folder.mkdir()
        argv, out = _old_output(folder, command)
        setups.append((argv, out, step, sig, work))
    with ThreadPoolExecutor(len(setups)) as pool:
        results = list(pool.map(lambda a: _signalled(a[0], a[2], a[3], a[4]), setups))
    for folder, (argv, out, step, sig, _), (landed, status, said) in zip(folders, setups, results):
        case = f"{argv[0]} {sig.name} in {step}"
        assert landed, case
        if out.is_dir():
            assert os.listdir(out) == ["report.md"], case
            assert (out / "report.md").read_text() == "old\n", case
        else:
            assert out.read_text() == "old\n", case
        left = sorted(set(os.listdir(folder)) - {out.name, ".paper.lock"})
        if sig == signal.SIGINT:
            assert status == 130 and said == ["asmcgen: interrupted"], (case, status, said)
            assert left == [], case
        else:
            assert status == -signal.SIGKILL and len(left) == 1, (case, left)
            atomic.write_file(out, "new\n")
            assert os.listdir(folder) == [out.name] and out.read_text() == "new\n", case


def test_a_config_with_a_byte_order_mark_reads_like_one_without(tmp_path):
    """Some editors write a UTF-8 byte-order mark first; it is not part of the TOML."""
    plain = ROOT / "asmcgen" / "configs" / "asmc.toml"
    marked = tmp_path / "asmc.toml"
    marked.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    assert laws.load_config(marked) == replace(laws.load_config(plain), source=str(marked))


def test_a_failing_compiler_of_the_nominal_flight_is_one_line_and_nothing_is_written(
    tmp_path, capsys, monkeypatch
):
    """The design check compiles the nominal flight: its gcc goes through the same runner."""
    import tempfile

    from asmcgen import nominal

    fake = tmp_path / "bin"
    _fake_tool(fake, "gcc", "echo 'gcc: fatal error: killed' >&2; exit 4")
    monkeypatch.setenv("PATH", f"{fake}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # no compiled flight cached there
    monkeypatch.setattr(nominal, "_LOADED", {})
    out = tmp_path / "out"
    _refused(
        capsys, ["generate", "-o", out], "gcc exited with status 4 (compiling the nominal", [out]
    )


def test_an_output_folder_of_the_users_own_is_refused_and_kept(tmp_path, capsys):
    """`simulate -o` and the figures folder of `montecarlo --out X.npz` at a folder holding a
    file asmcgen did not write: refused in one line (the campaign before it runs), nothing lost;
    asmcgen's own output folder is replaced on the next run."""
    mine = tmp_path / "results"
    mine.mkdir()
    (mine / "thesis.txt").write_text("precious\n")
    _refused(capsys, ["simulate", "-o", mine], "'thesis.txt', which asmcgen did not write")
    argv = ["montecarlo", "--runs", "2", "--out", tmp_path / "results.npz"]
    _refused(capsys, argv, "'thesis.txt', which asmcgen did not write")
    assert os.listdir(mine) == ["thesis.txt"] and not (tmp_path / "results.npz").exists()
    from asmcgen.codegen.render import OUTPUT_MARKER, write_atomically

    ours = tmp_path / "sim"
    write_atomically({"run-a.csv": "a\n"}, ours)
    write_atomically({"run-b.csv": "b\n"}, ours)  # other names: the marker lists run-a.csv
    assert sorted(os.listdir(ours)) == sorted([OUTPUT_MARKER, "run-b.csv"])


def test_a_file_added_to_an_earlier_output_is_refused_and_kept(tmp_path, capsys):
    """An output folder asmcgen wrote lists its files in its mark: a file the user put there
    since (or a folder of theirs) is theirs, and the next run refuses rather than delete it."""
    from asmcgen.codegen.render import write_atomically
    from asmcgen.errors import UserError

    ours = tmp_path / "sim"
    write_atomically({"run-a.csv": "a\n"}, ours)
    (ours / "notes.txt").write_text("mine\n")
    (ours / "sub").mkdir()
    with pytest.raises(UserError, match="'notes.txt' and 1 more, which asmcgen did not write"):
        write_atomically({"run-a.csv": "b\n"}, ours)
    _refused(capsys, ["simulate", "-o", ours], "'notes.txt' and 1 more, which asmcgen did not")
    assert (ours / "notes.txt").read_text() == "mine\n" and (
        ours / "run-a.csv"
    ).read_text() == "a\n"
    (ours / "notes.txt").unlink()
    (ours / "sub").rmdir()
    write_atomically({"run-a.csv": "b\n"}, ours)
    assert (ours / "run-a.csv").read_text() == "b\n"


def test_a_ctrl_c_that_a_library_swallows_still_stops_the_write(tmp_path, capsys, monkeypatch):
    """CasADi's argument conversion catches the KeyboardInterrupt of a Ctrl-C that lands inside
    it; the flight then goes on, but its output must not replace the old one."""
    from asmcgen import sim

    out = tmp_path / "sim"
    out.mkdir()
    (out / "paper.csv").write_text("old\n")
    real = sim.simulate

    def swallowing(*args, **kwargs):
        import contextlib

        with contextlib.suppress(KeyboardInterrupt):  # the handler raises, the library swallows
            os.kill(os.getpid(), signal.SIGINT)
        return real(*args, **kwargs)

    monkeypatch.setattr(cli, "simulate", swallowing)
    status = cli.main(["simulate", "--scenario", "paper", "-o", str(out)])
    assert status == 130 and "interrupted" in capsys.readouterr().err
    assert os.listdir(out) == ["paper.csv"] and (out / "paper.csv").read_text() == "old\n"


def test_ctrl_c_while_the_libraries_load_is_one_line_and_status_130():
    """The Ctrl-C arrives while CasADi is being imported, before any command runs."""
    code = (
        "import sys\n"
        "class Interrupt:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'casadi':\n"
        "            raise KeyboardInterrupt\n"
        "sys.meta_path.insert(0, Interrupt())\n"
        "from asmcgen.__main__ import main\n"
        "sys.exit(main())\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, "generate"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert (proc.returncode, proc.stderr) == (130, "asmcgen: interrupted\n")


def test_ctrl_c_while_the_arguments_are_read_is_one_line_and_status_130(capsys, monkeypatch):
    class Interrupted:
        def parse_args(self, argv):
            raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_parser", Interrupted)
    assert cli.main(["generate"]) == 130
    assert capsys.readouterr().err == "asmcgen: interrupted\n"


def test_the_lazy_api_names_are_listed_and_load_on_use():
    import asmcgen

    assert set(asmcgen.__all__) <= set(dir(asmcgen))
    assert asmcgen.UserError is UserError
    with pytest.raises(AttributeError, match="no attribute 'comp1le'"):
        asmcgen.comp1le  # noqa: B018

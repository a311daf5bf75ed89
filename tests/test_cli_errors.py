"""The command line's error boundary: every failure a user or the machine can cause is one line
and status 2, refused before any work and with nothing written; a bug keeps its traceback, exits
with status 1 and asks for a report; a reader that goes away (`| head`) is not an error."""

import os
import stat
import subprocess
import sys

import pytest

from asmcgen import cli, laws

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

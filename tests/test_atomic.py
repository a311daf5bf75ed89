"""Output folders are replaced atomically: at every instant the path holds the old or the new
complete folder, under concurrent writers, SIGKILL and Ctrl-C; files and links in the way are
refused, never deleted; permissions come from the umask; a killed run's leftovers go with the next
run."""

import os
import signal
import stat
import subprocess
import sys
import threading

import pytest

from asmcgen import atomic
from asmcgen.codegen.render import OUTPUT_MARKER, write_atomically
from asmcgen.errors import UserError

from conftest import ROOT

FILES = ("asmc.h", "asmc.c", "Makefile", "CMakeLists.txt", "toolchain-ardrone2.cmake")


def _version(tag: str) -> dict:
    return {name: f"{tag} {name}\n" * 50 for name in ("a.h", "a.c", "Makefile")}


def _complete(folder, versions) -> bool:
    """The folder holds exactly one of `versions`, every file of it."""
    try:
        names = sorted(set(os.listdir(folder)) - {OUTPUT_MARKER})  # asmcgen's mark, not content
        content = {n: (folder / n).read_text() for n in names}
    except FileNotFoundError:
        return False
    return any(content == v for v in versions)


def _poll(folder, versions) -> str:
    """One look at the folder at the path: "missing", "complete", "incomplete", or "replaced"
    when another folder took the path while it was being read (then what was read is a folder
    no longer at the path, which a reader that opened it keeps seeing being removed)."""
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    except FileNotFoundError:
        return "missing"
    try:
        content = {}
        for n in set(os.listdir(fd)) - {OUTPUT_MARKER}:  # asmcgen's mark, not content
            try:
                with open(os.open(n, os.O_RDONLY, dir_fd=fd)) as fh:
                    content[n] = fh.read()
            except FileNotFoundError:
                content[n] = None
        try:
            still_there = os.stat(folder).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            return "missing"
    finally:
        os.close(fd)
    if not still_there:
        return "replaced"
    return "complete" if any(content == v for v in versions) else "incomplete"


def test_concurrent_writers_never_fail_never_leak_and_a_reader_always_sees_a_folder(tmp_path):
    target = tmp_path / "out" / "a"
    versions = [_version(f"writer {i}") for i in range(4)]
    write_atomically(versions[0], target)
    errors, seen, stop = [], {}, threading.Event()

    def writer(i):
        try:
            for _ in range(25):
                write_atomically(versions[i], target)
        except Exception as exc:  # noqa: BLE001 - any failure is the finding
            errors.append(exc)

    def reader():
        while not stop.is_set():
            look = _poll(target, versions)
            seen[look] = seen.get(look, 0) + 1

    threads = [threading.Thread(target=writer, args=(i,)) for i in range(4)]
    poll = threading.Thread(target=reader)
    poll.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    stop.set()
    poll.join()
    assert errors == []
    assert seen.get("complete", 0) > 100, seen
    assert "missing" not in seen and "incomplete" not in seen, seen
    assert sorted(os.listdir(target.parent)) == [".a.lock", "a"]


def test_without_renameat2_two_renames_still_replace_the_folder(tmp_path, monkeypatch):
    monkeypatch.setattr(atomic, "_RENAMEAT2", None)
    target = tmp_path / "a"
    for tag in ("old", "new"):
        write_atomically(_version(tag), target)
    assert _complete(target, [_version("new")])
    assert sorted(os.listdir(tmp_path)) == [".a.lock", "a"]


@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_permissions_come_from_the_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        write_atomically(_version("x"), tmp_path / "sub" / "a")
    finally:
        os.umask(old)
    folder_mode = stat.S_IMODE(os.stat(tmp_path / "sub" / "a").st_mode)
    file_mode = stat.S_IMODE(os.stat(tmp_path / "sub" / "a" / "a.c").st_mode)
    assert folder_mode == 0o777 & ~mask and file_mode == 0o666 & ~mask
    assert stat.S_IMODE(os.stat(tmp_path / "sub").st_mode) == 0o777 & ~mask


@pytest.mark.parametrize("kind", ["file", "symlink"])
def test_a_file_or_link_in_the_way_is_refused_and_kept(tmp_path, kind):
    target = tmp_path / "a"
    if kind == "file":
        target.write_text("my notes\n")
    else:
        (tmp_path / "elsewhere").mkdir()
        target.symlink_to(tmp_path / "elsewhere")
    with pytest.raises(UserError, match="is a file|is a symbolic link"):
        write_atomically(_version("x"), target)
    if kind == "file":
        assert target.read_text() == "my notes\n"
    else:
        assert target.is_symlink() and os.listdir(tmp_path / "elsewhere") == []


def _generate_signalled_inside(out, step, sig, old):
    """`asmcgen generate -o OUT`, the step `step` of its write paused (the test hook) until
    `sig`, sent as soon as it announces that it entered it. Returns (whether the signal
    landed inside that pause, the exit status)."""
    env = {**os.environ, atomic.PAUSE_ENV: f"{step}:120", "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "asmcgen", "generate", "-o", str(out)],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
        env=env,
    )
    for line in proc.stderr:
        assert _complete(out / "asmc", [old, NEW]), "incomplete folder during the write"
        if line.strip() == f"asmcgen-test: enter {step}":
            break
    else:
        pytest.fail(f"the write never reached {step}")
    proc.send_signal(sig)
    rest = proc.stderr.read()
    status = proc.wait(timeout=60)
    return f"leave {step}" not in rest, status


NEW = {name: (ROOT / "generated" / "asmc" / name).read_text() for name in FILES}


@pytest.mark.parametrize(
    "step,sig",
    [
        ("before-swap", signal.SIGKILL),
        ("after-swap", signal.SIGKILL),
        ("after-swap", signal.SIGINT),
    ],
)
def test_generate_killed_inside_a_step_leaves_a_complete_folder(tmp_path, step, sig):
    out = tmp_path / "gen"
    old = {name: f"old {name}\n" for name in FILES}
    write_atomically(old, out / "asmc")
    landed, status = _generate_signalled_inside(out, step, sig, old)
    assert landed, "the signal did not land inside the pause"
    assert status == (-signal.SIGKILL if sig == signal.SIGKILL else 130)
    # Before the swap the old folder is there; after it, the new one.
    assert _complete(out / "asmc", [old if step == "before-swap" else NEW])
    if sig == signal.SIGINT:  # Ctrl-C cleans up after itself
        assert sorted(os.listdir(out)) == [".asmc.lock", "asmc"]
    else:  # SIGKILL cannot; the next run does
        assert len(os.listdir(out)) == 3
        write_atomically(NEW, out / "asmc")
        assert sorted(os.listdir(out)) == [".asmc.lock", "asmc"]

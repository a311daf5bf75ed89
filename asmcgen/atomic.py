"""Replacing an output folder so that its path always holds a complete folder, the old or the new.

The new folder is built in a hidden sibling (`.NAME.new-*`, same file system), then exchanged
with the old one in a single `renameat2(RENAME_EXCHANGE)` (Linux >= 3.15): no instant exists at
which the path is missing or half-written, whether the process is killed (SIGKILL, Ctrl-C)
between any two steps or not. The old folder, now at the sibling's name, is then removed. Where
the kernel or the file system cannot exchange, two renames are used instead (then a kill between
them leaves the old folder only in the hidden sibling).

Concurrent writers of the same path take turns on an exclusive `flock` of the sibling lock file
`.NAME.lock` (it stays, empty, so that every writer locks the same file). Under the lock, each
writer first removes the siblings that a killed run left behind. Folders and files get the
permissions of the umask, like `mkdir` and `cp`.

A path that is a regular file or a symbolic link is refused: this replaces folders only, and
never deletes what it did not write.

Result files (`write_file`) are written to a hidden sibling (`.NAME.tmp-PID-*`) and renamed over
the path in one `rename`, which replaces a file atomically: the path holds the old or the new
file. A sibling left by a killed run (its process gone) is removed by the next write. A folder,
a device or FIFO, or a symbolic link at the path is refused.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import shutil
import stat
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from .errors import UserError

_AT_FDCWD = -100
_RENAME_NOREPLACE = 1
_RENAME_EXCHANGE = 2

# Test hook, read only by the tests of atomicity: seconds to pause at each step of a write,
# announced on stderr as "asmcgen-test: enter STEP" and "asmcgen-test: leave STEP", so that a test
# can kill the process inside a step and know that it did.
PAUSE_ENV = "ASMCGEN_TEST_WRITE_PAUSE"


def _renameat2():
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return None
    fn.argtypes = (ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint)
    fn.restype = ctypes.c_int
    return fn


_RENAMEAT2 = _renameat2()


def _rename2(src: Path, dst: Path, flags: int) -> bool:
    """renameat2(src, dst, flags); False where the kernel or file system does not support it."""
    if _RENAMEAT2 is None:
        return False
    if _RENAMEAT2(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(dst))


def _pause(step: str) -> None:
    """SECONDS pauses at every step; STEP:SECONDS only at that one (a test that kills the
    process there gives it a long pause, so that a loaded machine cannot make it miss)."""
    value = os.environ.get(PAUSE_ENV)
    if not value:
        return
    only, _, seconds = value.rpartition(":")
    os.write(2, f"asmcgen-test: enter {step}\n".encode())
    if only in ("", step):
        time.sleep(float(seconds))
    os.write(2, f"asmcgen-test: leave {step}\n".encode())


def _nameable(path: Path, option: str) -> None:
    """Refuse a path whose last component names no entry that could be replaced."""
    if str(path) == "":
        raise UserError(f"{option} '': an empty path; name a file or folder")
    if Path(path).name in ("", ".", ".."):
        raise UserError(
            f"{option} {path}: names the folder itself (., .. or /), not an entry in it; "
            f"name a folder inside it"
        )


def check_folder_target(target: Path, option: str = "output folder") -> None:
    """Refuse, before any work, a folder path that is a file or a link, or that cannot be
    created or written."""
    _nameable(target, option)
    target = Path(target)
    try:
        info = os.lstat(target)
    except FileNotFoundError:
        info = None
    except OSError as exc:
        raise UserError(f"{target}: cannot write there: {exc.strerror}") from None
    if info is not None and stat.S_ISLNK(info.st_mode):
        raise UserError(
            f"{target}: is a symbolic link; asmcgen replaces folders only (remove "
            f"it, or choose another output folder)"
        )
    if info is not None and not stat.S_ISDIR(info.st_mode):
        raise UserError(
            f"{target}: is a file, not a folder; asmcgen would not delete it (remove "
            f"it, or choose another output folder)"
        )
    writable_parent(target)


def writable_parent(path: Path) -> None:
    """Refuse a path whose folder cannot hold a new entry: the nearest existing ancestor must be
    a folder in which a file can be created (tried, then removed: permission bits do not tell
    about read-only mounts, /proc, or root)."""
    path = Path(os.path.abspath(path))
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        if ancestor.is_symlink():  # a dangling link: mkdir would fail
            break
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise UserError(f"{path}: cannot write there: {ancestor} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".asmcgen-probe-", dir=ancestor)
    except OSError as exc:
        raise UserError(f"{path}: cannot write there: {ancestor}: {exc.strerror}") from None
    os.close(fd)
    os.unlink(probe)


def check_file_target(path: Path, option: str, *, not_same_as: Path | None = None) -> None:
    """Refuse, before any work, an output file path that is empty, a folder, a device or FIFO,
    a symbolic link (dangling or not: the write would replace the link, not what it points to),
    the input file `not_same_as`, a folder that does not exist (a result file is one name in a
    folder of the user's: a mistyped folder is refused, not created), or a place where no file
    can be created."""
    _nameable(path, option)
    path = Path(path)
    try:
        info = os.lstat(path)
    except FileNotFoundError:
        info = None
    except OSError as exc:
        raise UserError(f"{option} {path}: cannot write there: {exc.strerror}") from None
    if info is not None:
        if stat.S_ISLNK(info.st_mode):
            where = os.readlink(path) + ("" if path.exists() else ", which does not exist")
            raise UserError(
                f"{option} {path}: is a symbolic link (to {where}); asmcgen replaces files, "
                f"not links: remove it, or name the file itself"
            )
        if stat.S_ISDIR(info.st_mode):
            raise UserError(f"{option} {path}: is a folder; expected a file name")
        if not stat.S_ISREG(info.st_mode):
            raise UserError(f"{option} {path}: not a regular file (a device, FIFO or socket)")
        if not_same_as is not None and _same_file(path, Path(not_same_as)):
            raise UserError(
                f"{option} {path}: the same file as the input {not_same_as}; write to another "
                f"file (the input would be lost if anything went wrong)"
            )
    elif not path.parent.is_dir():
        raise UserError(f"{option} {path}: no folder {path.parent}")
    writable_parent(path)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


# Set by the SIGINT handler of the command line: a library may swallow the KeyboardInterrupt it
# raises (CasADi's argument conversion does), so every write asks again before it starts and
# before its rename, and an interrupted run never replaces its output.
_interrupted = False


def on_sigint(signum: int, frame: object) -> None:
    """The command line's SIGINT handler: note the interrupt, then interrupt as Python does."""
    global _interrupted
    _interrupted = True
    raise KeyboardInterrupt


def interrupted() -> bool:
    return _interrupted


def clear_interrupt() -> None:
    """Forget an interrupt: a command starts and ends with none pending."""
    global _interrupted
    _interrupted = False


def _stop_if_interrupted() -> None:
    if _interrupted:
        raise KeyboardInterrupt


def write_file(path: Path, data: str | bytes) -> None:
    """Replace the file `path` by `data` atomically (module docstring); permissions from the
    umask."""
    path = Path(path)
    _stop_if_interrupted()
    check_file_target(path, "output file")
    _remove_dead_temporaries(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}-{time.monotonic_ns()}")
    raw = data.encode("utf-8") if isinstance(data, str) else data
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
        _pause("before-rename")
        _stop_if_interrupted()
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _remove_dead_temporaries(path: Path) -> None:
    """The `write_file` siblings of `path` whose writer no longer runs (killed mid-write)."""
    prefix = f".{path.name}.tmp-"
    for p in path.parent.iterdir():
        if not p.name.startswith(prefix):
            continue
        pid = p.name[len(prefix) :].split("-")[0]
        if pid.isdigit() and not _alive(int(pid)):
            p.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_leftovers(parent: Path, name: str) -> None:
    """The hidden siblings of a run that was killed (new folders never swapped in, old ones
    swapped out but not removed), and those of the earlier two-rename scheme."""
    for p in parent.iterdir():
        if p.name.startswith((f".{name}.new-", f".{name}.old-", f".{name}.old.")):
            shutil.rmtree(p, ignore_errors=True)


def replace_folder(target: Path, fill: Callable[[Path], object]) -> None:
    """Make `target` the folder that `fill(folder)` writes, atomically (module docstring)."""
    target = Path(target)
    _stop_if_interrupted()
    check_folder_target(target)
    parent, name = target.parent, target.name
    try:
        parent.mkdir(parents=True, exist_ok=True)
        lock = os.open(parent / f".{name}.lock", os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as exc:
        raise UserError(f"{parent}: cannot write there: {exc.strerror}") from None
    try:
        fcntl.flock(lock, fcntl.LOCK_EX)
        _remove_leftovers(parent, name)
        check_folder_target(target)  # again: another writer may have acted meanwhile
        fresh = parent / f".{name}.new-{os.getpid()}-{time.monotonic_ns()}"
        try:
            os.mkdir(fresh, 0o777)  # the umask applies, as for mkdir(1)
            fill(fresh)
            _pause("before-swap")
            _stop_if_interrupted()
            if target.is_dir() and _rename2(fresh, target, _RENAME_EXCHANGE):
                # `fresh` now names the old folder.
                _pause("after-swap")
                shutil.rmtree(fresh, ignore_errors=True)
            elif not target.exists() and _rename2(fresh, target, _RENAME_NOREPLACE):
                pass
            else:
                _two_renames(fresh, target)
        except OSError as exc:
            shutil.rmtree(fresh, ignore_errors=True)
            raise UserError(f"{target}: cannot write: {exc.strerror or exc}") from None
        except BaseException:
            shutil.rmtree(fresh, ignore_errors=True)
            raise
    finally:
        os.close(lock)  # releases the lock


def _two_renames(fresh: Path, target: Path) -> None:
    """Where renameat2 is not available: the old folder aside, the new one in, the old removed."""
    if not target.exists():
        os.rename(fresh, target)
        return
    old = target.parent / f".{target.name}.old-{os.getpid()}-{time.monotonic_ns()}"
    os.rename(target, old)
    try:
        _pause("between-renames")
        os.rename(fresh, target)
    except BaseException:
        if not target.exists():
            os.rename(old, target)  # put the old folder back
        raise
    shutil.rmtree(old, ignore_errors=True)

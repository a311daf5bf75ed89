"""Running the external tools (gcc, make, qemu-arm, valgrind, binutils): every call has a
timeout, and every way a tool can fail (not installed, killed by the timeout, non-zero exit)
becomes one `ToolError` line naming the tool and its exit status, with the tail of its output.

The only module that starts tools and waits for them; the code that needs one calls `run`.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
from collections.abc import Mapping, Sequence
from typing import IO

from .errors import ToolError

# Long enough for the slowest legitimate call here (a sanitizer build, a callgrind run of the
# benchmark, qemu-arm counting instructions), short enough that a hung tool is reported. The
# environment variable ASMCGEN_TOOL_TIMEOUT (seconds) sets another limit for every call.
DEFAULT_TIMEOUT = 600.0
TIMEOUT_ENV = "ASMCGEN_TOOL_TIMEOUT"


def timeout_limit(default: float = DEFAULT_TIMEOUT) -> float:
    """The time limit of one tool call: ASMCGEN_TOOL_TIMEOUT if set, else `default`."""
    text = os.environ.get(TIMEOUT_ENV)
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value < 1e6:
        raise ToolError(f"{TIMEOUT_ENV}={text!r}: expected a number of seconds in (0, 1e6)")
    return value


_TAIL = 400  # characters of a failing tool's output quoted in the one-line message


def tool_name(cmd: Sequence[str]) -> str:
    return os.path.basename(str(cmd[0]))


def _started_name(proc: subprocess.Popen) -> str:
    """The tool's name of a process that `start` began (always with a list of arguments)."""
    args = proc.args
    return tool_name([str(a) for a in args] if isinstance(args, list) else [str(args)])


def _pipe(stream: IO | None) -> IO:
    """A pipe of a process that `start` began (all three are pipes)."""
    assert stream is not None, "started without a pipe"
    return stream


def require(*tools: str, hint: str = "") -> None:
    """Refuse, before any work, when one of `tools` is not on PATH."""
    missing = [t for t in tools if shutil.which(t) is None]
    if missing:
        raise ToolError(f"{', '.join(missing)} not found on PATH" + (f"; {hint}" if hint else ""))


def _tail(text: str | bytes | None) -> str:
    if not text:
        return ""
    if isinstance(text, bytes):
        text = text.decode(errors="replace")
    tail = " ".join(text.split())[-_TAIL:]
    return f": {tail}" if tail else ""


def describe_status(tool: str, returncode: int) -> str:
    if returncode < 0:
        try:
            sig = signal.Signals(-returncode).name
        except ValueError:
            sig = f"signal {-returncode}"
        return f"{tool} was killed by {sig}"
    return f"{tool} exited with status {returncode}"


def run(
    cmd: Sequence[str],
    *,
    timeout: float | None = None,
    check: bool = True,
    text: bool = True,
    env: Mapping[str, str] | None = None,
    what: str = "",
    cwd: str | None = None,
    feed: str | bytes | None = None,
    core: int | None = None,
) -> subprocess.CompletedProcess:
    """Run `cmd` with its output captured. With `check`, a non-zero exit is a `ToolError`;
    without, the caller reads `returncode` (a fuzzer that fails is a result, not an error).
    `feed` is written to its standard input; `what` says what the call was for, in the message;
    `core`, if given, is the one CPU the tool may run on (a timing that another core's load
    must not disturb)."""
    cmd = [str(c) for c in cmd]
    tool = tool_name(cmd)
    timeout = timeout_limit() if timeout is None else timeout
    doing = f" ({what})" if what else ""
    try:
        # A session of its own, so that a timeout stops the tool's children too (make's gcc),
        # which would otherwise hold the pipes open.
        child = subprocess.Popen(
            cmd,
            stdin=subprocess.PIPE if feed is not None else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=text,
            cwd=cwd,
            env=dict(env) if env is not None else None,
            start_new_session=True,
            preexec_fn=None if core is None else lambda: os.sched_setaffinity(0, {core}),
        )
    except FileNotFoundError:
        raise ToolError(f"{tool}{doing}: not found; install it (see the README's set-up)") from None
    except PermissionError as exc:
        raise ToolError(f"{tool}{doing}: cannot run: {exc.strerror}") from None
    try:
        out, err = child.communicate(feed, timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill_group(child)
        out, err = child.communicate()
        raise ToolError(
            f"{tool}{doing}: no answer within {timeout:g} s; stopped{_tail(err or out)}"
        ) from None
    except BaseException:  # Ctrl-C: leave no tool running behind us
        _kill_group(child)
        child.wait()
        raise
    proc = subprocess.CompletedProcess(cmd, child.returncode, out, err)
    if check and proc.returncode != 0:
        raise ToolError(
            f"{describe_status(tool, proc.returncode)}{doing}{_tail(proc.stderr or proc.stdout)}"
        )
    return proc


def _kill_group(child: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(child.pid, signal.SIGKILL)


# A running tool that answers frame by frame (the firmware under qemu-arm in `asmcgen pil`) gets
# this long per answer; a healthy one answers in milliseconds, after a start-up of about 1 s.
ANSWER_TIMEOUT = 30.0


def start(cmd: Sequence[str], what: str = "") -> subprocess.Popen:
    """Start a tool that talks over pipes (stdin, stdout and stderr all piped)."""
    cmd = [str(c) for c in cmd]
    try:
        return subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE
        )
    except OSError as exc:
        doing = f" ({what})" if what else ""
        raise ToolError(f"{tool_name(cmd)}{doing}: cannot run: {exc.strerror}") from None


def read_exactly(
    proc: subprocess.Popen, n: int, what: str = "", timeout: float | None = None
) -> bytes:
    """`n` bytes of `proc`'s standard output, or fewer if it closes it; a tool that does not
    answer within `timeout` is killed and reported."""
    import select
    import time

    timeout = timeout_limit(ANSWER_TIMEOUT) if timeout is None else timeout
    deadline = time.monotonic() + timeout
    fd = _pipe(proc.stdout).fileno()
    buf = b""
    while len(buf) < n:
        remaining = deadline - time.monotonic()
        ready = select.select([fd], [], [], max(remaining, 0))[0] if remaining > 0 else []
        if not ready:
            proc.kill()
            proc.wait()
            doing = f" ({what})" if what else ""
            raise ToolError(
                f"{_started_name(proc)}{doing}: no answer within {timeout:g} s; stopped"
            )
        chunk = os.read(fd, n - len(buf))
        if not chunk:
            break
        buf += chunk
    return buf


def finish(proc: subprocess.Popen, timeout: float = 30.0) -> int:
    """Close the standard input of a tool started by `start` and wait for it to exit; one that
    does not within `timeout` is killed. Its exit status."""
    with contextlib.suppress(BrokenPipeError):
        _pipe(proc.stdin).close()
    try:
        rc = proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        rc = proc.wait()
    _pipe(proc.stdout).close()
    _pipe(proc.stderr).close()
    return rc


def stopped(proc: subprocess.Popen, what: str = "") -> ToolError:
    """The error of a tool that stopped answering: its exit status and the tail of its stderr."""
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    err = proc.stderr.read() if proc.stderr else b""
    doing = f" ({what})" if what else ""
    return ToolError(f"{describe_status(_started_name(proc), proc.returncode)}{doing}{_tail(err)}")

"""Running the external tools (gcc, make, qemu-arm, valgrind, binutils): every call has a
timeout, and every way a tool can fail (not installed, killed by the timeout, non-zero exit)
becomes one `ToolError` line naming the tool and its exit status, with the tail of its output.

The only module that starts tools and waits for them; the code that needs one calls `run`.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
from typing import Mapping, Sequence

from .errors import ToolError

# Long enough for the slowest legitimate call here (a sanitizer build, a callgrind run of the
# benchmark, qemu-arm counting instructions), short enough that a hung tool is reported.
DEFAULT_TIMEOUT = 600.0
_TAIL = 400     # characters of a failing tool's output quoted in the one-line message


def tool_name(cmd: Sequence[str]) -> str:
    return os.path.basename(str(cmd[0]))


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


def run(cmd: Sequence[str], *, timeout: float = DEFAULT_TIMEOUT, check: bool = True,
        text: bool = True, env: Mapping[str, str] | None = None, what: str = "",
        cwd: str | None = None, input: str | bytes | None = None
        ) -> subprocess.CompletedProcess:
    """Run `cmd` with its output captured. With `check`, a non-zero exit is a `ToolError`;
    without, the caller reads `returncode` (a fuzzer that fails is a result, not an error).
    `what` says what the call was for, in the message."""
    cmd = [str(c) for c in cmd]
    tool = tool_name(cmd)
    doing = f" ({what})" if what else ""
    try:
        # A session of its own, so that a timeout stops the tool's children too (make's gcc),
        # which would otherwise hold the pipes open.
        child = subprocess.Popen(cmd, stdin=subprocess.PIPE if input is not None else
                                 subprocess.DEVNULL, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=text, cwd=cwd,
                                 env=dict(env) if env is not None else None,
                                 start_new_session=True)
    except FileNotFoundError:
        raise ToolError(f"{tool}{doing}: not found; install it (see the README's set-up)"
                        ) from None
    except PermissionError as exc:
        raise ToolError(f"{tool}{doing}: cannot run: {exc.strerror}") from None
    try:
        out, err = child.communicate(input, timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill_group(child)
        out, err = child.communicate()
        raise ToolError(f"{tool}{doing}: no answer within {timeout:g} s; stopped"
                        f"{_tail(err or out)}") from None
    except BaseException:       # Ctrl-C: leave no tool running behind us
        _kill_group(child)
        child.wait()
        raise
    proc = subprocess.CompletedProcess(cmd, child.returncode, out, err)
    if check and proc.returncode != 0:
        raise ToolError(f"{describe_status(tool, proc.returncode)}{doing}"
                        f"{_tail(proc.stderr or proc.stdout)}")
    return proc


def _kill_group(child: subprocess.Popen) -> None:
    try:
        os.killpg(child.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass

"""Putting the firmware on an AR.Drone 2.0 the way its owners do: FTP to /data/video, then a
telnet shell to check the upload, stop what runs, put the new firmware in place and start it.

Only the standard library: ftplib for the upload, a socket for telnet (the drone's telnetd gives
a root shell without login; the client refuses every option it is offered).

Nothing here trusts the drone's side to behave:
- every step (the upload, the shell's greeting, each command) has one overall deadline, however
  slowly the other side drips its bytes; a watchdog closes the connection when it passes;
- every reply is capped (at most `MAX_REPLY` bytes, kept in one growing buffer), so a flood
  is cut off at once instead of being buffered;
- every name sent to the shell is quoted (`shlex.quote`), and names that FTP's line protocol
  cannot carry (control characters, a slash) are refused;
- every remote command's exit status comes back after a marker (`echo @@asmc-status $?@@`) and
  is checked; a shell that does not run commands is refused;
- the uploaded size is read on the drone (`wc -c`) and compared before the upload replaces
  anything, and the running firmware is stopped, and waited for, before it is replaced.
"""

from __future__ import annotations

import contextlib
import ftplib
import re
import shlex
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from .errors import UserError

DEFAULT_HOST = "192.168.1.1"
REMOTE_DIR = "/data/video"  # the FTP server's root on the drone
ARM_FIFO = "/tmp/asmc-arm"  # the firmware's stdin: token `a` arms, `l` lands; a `d` byte disarms
MAX_REPLY = 64 * 1024  # bytes: a shell greeting or a command's reply is far smaller
UPLOAD_RATE = 50e3  # bytes/s the deadline of the upload allows, on top of `timeout`
STOP_WAIT = 5  # s the old firmware gets to exit before SIGKILL

IAC, DONT, DO, WONT, WILL, SB, SE = 255, 254, 253, 252, 251, 250, 240
_MARK = "@@asmc-status"
_STATUS = re.compile(rb"@@asmc-status (\d+)@@")
# What FTP (one command per line) and the drone's file system can carry as a file name.
_NAME = re.compile(r"[^\x00-\x20\x7f/\\]+\Z")


@dataclass(frozen=True)
class Drone:
    host: str = DEFAULT_HOST
    ftp_port: int = 21
    telnet_port: int = 23
    timeout: float = 20.0  # s, the deadline of each step (above STOP_WAIT)
    prompt: bytes = b"# "

    def __post_init__(self):
        for what, port in (("FTP", self.ftp_port), ("telnet", self.telnet_port)):
            if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
                raise UserError(f"{what} port {port!r}: expected a port number in 1-65535")


class Deadline:
    """One overall time limit for a step; on expiry, `watch`ed sockets are shut down, which
    wakes any read or write blocked on them."""

    def __init__(self, seconds: float, what: str):
        self.what, self.seconds = what, seconds
        self.end = time.monotonic() + seconds
        self.expired = False
        self._sockets: list[socket.socket] = []
        self._timer = threading.Timer(seconds, self._expire)
        self._timer.daemon = True
        self._timer.start()

    @property
    def watched(self) -> list[socket.socket]:
        return self._sockets

    def watch(self, sock: socket.socket | None) -> None:
        if sock is not None:
            self._sockets.append(sock)
            if self.expired:
                self._expire()

    def remaining(self) -> float:
        left = self.end - time.monotonic()
        if left <= 0 or self.expired:
            raise TimeoutError(f"{self.what}: no complete answer within {self.seconds:.3g} s")
        return left

    def _expire(self) -> None:
        self.expired = True
        for s in self._sockets:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)

    def error(self, exc: BaseException) -> str:
        if self.expired or isinstance(exc, TimeoutError):
            return f"no complete answer within {self.seconds:.3g} s"
        return str(exc) or type(exc).__name__

    def cancel(self) -> None:
        self._timer.cancel()


def remote_path(name: str) -> str:
    return f"{REMOTE_DIR}/{name}"


def stop_commands(name: str) -> list[str]:
    """Stop the stock autopilot, and a firmware of this name that may run from an earlier
    deploy, waiting for it to exit (it holds the motors and its single-instance lock)."""
    q = shlex.quote(name)
    return [
        # killall fails when nothing runs: the check is that nothing runs afterwards.
        "killall -9 program.elf.respawner.sh program.elf 2>/dev/null; "
        "! pidof program.elf >/dev/null",
        f"killall {q} 2>/dev/null; i=0; while pidof {q} >/dev/null && [ $i -lt {STOP_WAIT} ]; "
        f"do sleep 1; i=$((i+1)); done; killall -9 {q} 2>/dev/null; ! pidof {q} >/dev/null",
    ]


def start_commands(name: str) -> list[str]:
    """Put the uploaded firmware in place and start it. The firmware reads its arm commands on
    stdin, opened read-write on a FIFO so that it never sees an end of file and the operator can
    write to it at any time. The last command checks that it still runs a second later."""
    path, part = shlex.quote(remote_path(name)), shlex.quote(remote_path(name) + ".part")
    log = shlex.quote(remote_path(name) + ".log")
    return [
        f"mv -f {part} {path}",
        f"chmod 755 {path}",
        f"rm -f {ARM_FIFO} && mkfifo {ARM_FIFO}",
        f"{path} <> {ARM_FIFO} > {log} 2>&1 &",
        f"sleep 1; pidof {shlex.quote(name)} >/dev/null",
    ]


def size_command(name: str) -> str:
    return f"wc -c < {shlex.quote(remote_path(name) + '.part')}"


class _FTP(ftplib.FTP):
    """ftplib's client, its control connection (from its first read, the greeting) and its data
    connections shown to the deadline."""

    deadline: Deadline | None = None

    def getline(self):
        if self.deadline is not None and self.sock not in self.deadline.watched:
            self.deadline.watch(self.sock)
        return super().getline()

    def ntransfercmd(self, cmd, rest=None):
        conn, size = super().ntransfercmd(cmd, rest)
        if self.deadline is not None:
            self.deadline.watch(conn)
        return conn, size


def upload(drone: Drone, binary: Path) -> None:
    """FTP the binary to the drone under a temporary name (NAME.part), within one deadline."""
    name = binary.name
    size = binary.stat().st_size
    deadline = Deadline(drone.timeout + size / UPLOAD_RATE, f"FTP to {drone.host}")
    try:
        with _FTP() as ftp:
            ftp.deadline = deadline
            ftp.connect(drone.host, drone.ftp_port, timeout=deadline.remaining())
            ftp.login()
            with open(binary, "rb") as fh:
                reply = ftp.storbinary(f"STOR {name}.part", fh)
            if not reply.startswith("226"):
                raise ftplib.error_reply(reply)
            deadline.remaining()
    except (OSError, EOFError, ftplib.Error) as exc:
        why = (
            "the server closed the connection"
            if isinstance(exc, EOFError) and not deadline.expired
            else deadline.error(exc)
        )
        raise UserError(f"FTP to {drone.host}:{drone.ftp_port} failed: {why}") from None
    finally:
        deadline.cancel()


class Telnet:
    """Just enough telnet for a shell: option negotiation refused, commands sent a line at a
    time, every reply bounded in time (the current step's deadline) and in size."""

    def __init__(self, drone: Drone, deadline: Deadline):
        self.drone = drone
        self.deadline = deadline
        self.sock = socket.create_connection((drone.host, drone.telnet_port), deadline.remaining())
        deadline.watch(self.sock)
        self.pending = b""

    def _receive(self) -> bytes:
        self.sock.settimeout(self.deadline.remaining())
        data = self.sock.recv(4096)
        if not data:
            self.deadline.remaining()  # a shutdown by the deadline is a timeout
            raise ConnectionError("the drone closed the telnet connection")
        out, i = bytearray(), 0
        data = self.pending + data
        self.pending = b""
        while i < len(data):
            b = data[i]
            if b != IAC:
                out.append(b)
                i += 1
                continue
            if i + 1 >= len(data) or (data[i + 1] in (DO, DONT, WILL, WONT) and i + 2 >= len(data)):
                self.pending = data[i:]  # a command split across reads
                break
            cmd = data[i + 1]
            if cmd in (DO, DONT, WILL, WONT):
                opt = data[i + 2]
                if cmd == DO:
                    self.sock.sendall(bytes([IAC, WONT, opt]))
                elif cmd == WILL:
                    self.sock.sendall(bytes([IAC, DONT, opt]))
                i += 3
            elif cmd == IAC:
                out.append(IAC)
                i += 2
            else:
                i += 2
        return bytes(out)

    def read_until(self, done) -> bytes:
        """Bytes up to the point where `done(text)` holds, at most MAX_REPLY of them."""
        text = bytearray()
        while True:
            text += self._receive()
            if len(text) > MAX_REPLY:
                raise ConnectionError(
                    f"the drone sent more than {MAX_REPLY} bytes without a prompt"
                )
            if done(text):
                return bytes(text)

    def wait_prompt(self) -> str:
        prompt = self.drone.prompt
        return self.read_until(lambda text: text.endswith(prompt)).decode(errors="replace")

    def run(self, command: str) -> tuple[int, str]:
        """Run `command`; its exit status and its output (with the echoed command line)."""
        self.sock.settimeout(self.deadline.remaining())
        # After `CMD &` the marker follows without `;` (`& ;` is not sh); the status is then
        # that of starting it in the background, and what runs is checked by the next command.
        sep = " " if command.rstrip().endswith("&") else "; "
        self.sock.sendall(f'{command}{sep}echo "{_MARK} $?@@"\n'.encode())
        prompt = self.drone.prompt
        text = self.read_until(lambda t: t.endswith(prompt) and _STATUS.search(t) is not None)
        m = _STATUS.findall(text)
        return int(m[-1]), text.decode(errors="replace")

    def close(self) -> None:
        self.sock.close()


def _shell(drone: Drone, steps, log) -> list[str]:
    """Open the shell, then run each (command, check) of `steps`, each within its own deadline;
    `check(status, output)` returns an error message or None. Returns the commands run."""
    where = f"telnet to {drone.host}:{drone.telnet_port}"
    deadline = Deadline(drone.timeout, where)
    shell = None
    try:
        shell = Telnet(drone, deadline)
        shell.wait_prompt()
    except (OSError, ConnectionError) as exc:
        if shell is not None:
            shell.close()
        raise UserError(f"{where} failed: {deadline.error(exc)}") from None
    finally:
        deadline.cancel()
    sent = []
    try:
        for command, check in steps:
            log(f"telnet {drone.host}:{drone.telnet_port} $ {command}")
            shell.deadline = deadline = Deadline(drone.timeout, where)
            deadline.watch(shell.sock)
            try:
                status, output = shell.run(command)
            except (OSError, ConnectionError) as exc:
                raise UserError(f"{where} failed at `{command}`: {deadline.error(exc)}") from None
            finally:
                deadline.cancel()
            sent.append(command)
            problem = check(status, output)
            if problem:
                raise UserError(f"{where}: `{command}` {problem}")
    finally:
        shell.close()
    return sent


def _succeeded(status: int, output: str) -> str | None:
    if status == 0:
        return None
    said = " ".join(line.strip() for line in output.splitlines()[1:-1] if _MARK not in line)[-200:]
    return f"failed with status {status}" + (f": {said}" if said else "")


def deploy(drone: Drone, binary: Path, log=print) -> list[str]:
    """Upload `binary`, check it on the drone, stop what runs, put it in place and start it;
    returns the commands run over telnet."""
    binary = Path(binary)
    if not binary.is_file():
        raise UserError(f"{binary}: no firmware; build it with `asmcgen build --target ardrone2`")
    name = binary.name
    if not _NAME.match(name) or name.startswith("-"):
        raise UserError(
            f"{binary}: the name {name!r} cannot be sent over FTP and the shell "
            f"safely; rename the file (letters, digits, . _ + -)"
        )
    size = binary.stat().st_size
    log(f"FTP {binary} -> {drone.host}:{drone.ftp_port} {remote_path(name)}.part")
    upload(drone, binary)

    def same_size(status: int, output: str) -> str | None:
        if status != 0:
            return _succeeded(status, output)
        numbers = re.findall(r"^\s*(\d+)\s*$", output, re.M)
        if not numbers or int(numbers[-1]) != size:
            got = numbers[-1] if numbers else "no size"
            return (
                f"found {got} bytes on the drone, not the {size} sent: the upload is "
                f"incomplete; nothing was replaced"
            )
        return None

    steps = [(size_command(name), same_size)]
    steps += [(c, _succeeded) for c in stop_commands(name) + start_commands(name)]
    commands = _shell(drone, steps, log)
    log(
        f"started; arm with `echo a > {ARM_FIFO}`, disarm with `echo d > {ARM_FIFO}` "
        f"(telnet {drone.host}); log in {remote_path(name)}.log"
    )
    return commands

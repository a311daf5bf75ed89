"""Putting the firmware on an AR.Drone 2.0 the way its owners do: FTP to /data/video, then a
telnet shell to stop the stock autopilot and start the firmware.

Only the standard library: ftplib for the upload, a socket for telnet (the drone's telnetd gives
a root shell without login; the client refuses every option it is offered and waits for the
shell prompt between commands).
"""

from __future__ import annotations

import ftplib
import socket
from dataclasses import dataclass
from pathlib import Path

from .errors import UserError

DEFAULT_HOST = "192.168.1.1"
REMOTE_DIR = "/data/video"        # the FTP server's root on the drone
ARM_FIFO = "/tmp/asmc-arm"        # the firmware's stdin: token `a` arms, `l` lands; a `d` byte disarms

IAC, DONT, DO, WONT, WILL, SB, SE = 255, 254, 253, 252, 251, 250, 240


@dataclass(frozen=True)
class Drone:
    host: str = DEFAULT_HOST
    ftp_port: int = 21
    telnet_port: int = 23
    timeout: float = 10.0
    prompt: bytes = b"# "


def start_commands(name: str) -> list[str]:
    """The shell commands that replace the stock autopilot by the uploaded firmware. The firmware
    reads its arm commands on stdin, opened read-write on a FIFO so that it never sees an end of
    file and the operator can write to it at any time."""
    path = f"{REMOTE_DIR}/{name}"
    return [
        "killall -9 program.elf.respawner.sh program.elf",
        f"chmod 755 {path}",
        f"rm -f {ARM_FIFO} && mkfifo {ARM_FIFO}",
        f"{path} <> {ARM_FIFO} > {path}.log 2>&1 &",
    ]


def upload(drone: Drone, binary: Path) -> None:
    """FTP the binary to the drone under a temporary name, then rename it into place."""
    name = binary.name
    try:
        with ftplib.FTP() as ftp:
            ftp.connect(drone.host, drone.ftp_port, timeout=drone.timeout)
            ftp.login()
            with open(binary, "rb") as fh:
                ftp.storbinary(f"STOR {name}.part", fh)
            ftp.rename(f"{name}.part", name)
    except (OSError, ftplib.Error) as exc:
        raise UserError(f"FTP to {drone.host}:{drone.ftp_port} failed: {exc}") from None


class Telnet:
    """Just enough telnet for a shell: option negotiation refused, commands sent a line at a time."""

    def __init__(self, drone: Drone):
        self.drone = drone
        self.sock = socket.create_connection((drone.host, drone.telnet_port), drone.timeout)
        self.pending = b""

    def _receive(self) -> bytes:
        data = self.sock.recv(4096)
        if not data:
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
                self.pending = data[i:]     # a command split across reads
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

    def wait_prompt(self) -> str:
        text = b""
        while not text.endswith(self.drone.prompt):
            text += self._receive()
        return text.decode(errors="replace")

    def run(self, command: str) -> str:
        self.sock.sendall(command.encode() + b"\n")
        return self.wait_prompt()

    def close(self) -> None:
        self.sock.close()


def deploy(drone: Drone, binary: Path, log=print) -> list[str]:
    """Upload `binary` and start it; returns the commands run over telnet."""
    binary = Path(binary)
    if not binary.is_file():
        raise UserError(f"{binary}: no firmware; build it with `asmcgen build --target ardrone2`")
    log(f"FTP {binary} -> {drone.host}:{drone.ftp_port} {REMOTE_DIR}/{binary.name}")
    upload(drone, binary)
    commands = start_commands(binary.name)
    try:
        shell = Telnet(drone)
        try:
            shell.wait_prompt()
            for c in commands:
                log(f"telnet {drone.host}:{drone.telnet_port} $ {c}")
                shell.run(c)
        finally:
            shell.close()
    except (OSError, ConnectionError) as exc:
        raise UserError(f"telnet to {drone.host}:{drone.telnet_port} failed: {exc}") from None
    log(f"started; arm with `echo a > {ARM_FIFO}`, disarm with `echo d > {ARM_FIFO}` "
        f"(telnet {drone.host}); log in {REMOTE_DIR}/{binary.name}.log")
    return commands

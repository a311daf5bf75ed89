"""`asmcgen deploy` against fake drones that the tests start on 127.0.0.1, never a real address.

The well-behaved drone: an FTP server rooted like the drone's /data/video, and a telnet-style
root shell that negotiates options the way telnetd does and runs each command in a real `sh`
whose file system is the FTP root (/data/video and the arm FIFO are mapped into the test's
folder) and whose `killall` and `pidof` see only a process table of the test's own processes.
The hostile drones: servers that close early, drip a byte at a time, flood, lie about uploads,
or run no command at all. Each is refused with one line within the step's deadline."""

import contextlib
import os
import re
import shlex
import socket
import socketserver
import subprocess
import threading
import time

import pytest

from asmcgen import cli, deploy
from asmcgen.errors import UserError

from conftest import run_cli

pyftpdlib = pytest.importorskip("pyftpdlib")
from pyftpdlib.authorizers import DummyAuthorizer  # noqa: E402
from pyftpdlib.handlers import FTPHandler  # noqa: E402
from pyftpdlib.servers import FTPServer  # noqa: E402

IAC, DO, WILL, WONT = 255, 253, 251, 252
ECHO, SUPPRESS_GO_AHEAD = 1, 3
DEADLINE = 1.5  # s, the deadline of each step in the hostile tests

# The firmware the tests upload: a script that registers itself in the fake process table.
FIRMWARE = b'#!/bin/sh\necho $$ > "$PROCS/$(basename "$0")"\nexec sleep 30\n'
FAKE_TOOLS = {
    # pidof NAME: the process registered under NAME is alive.
    "pidof": '[ -s "$PROCS/$1" ] && kill -0 "$(cat "$PROCS/$1")" 2>/dev/null',
    # killall [-SIG] NAME...: kill the registered processes; status 1 when there was none.
    "killall": 'sig=TERM; found=1\nfor a in "$@"; do case "$a" in -*) sig="${a#-}";; *)\n'
    '  if [ -s "$PROCS/$a" ]; then kill -"$sig" "$(cat "$PROCS/$a")" 2>/dev/null;\n'
    '  rm -f "$PROCS/$a"; found=0; fi;; esac; done\nexit $found',
}


class Shell(socketserver.StreamRequestHandler):
    """A root shell: asks for two options (telnetd does), prompts, runs each line."""

    def handle(self):
        srv = self.server
        self.wfile.write(bytes([IAC, DO, ECHO, IAC, WILL, SUPPRESS_GO_AHEAD]))
        self.wfile.write(b"\r\n\r\nBusyBox v1.14.0 (fake) built-in shell (ash)\r\n# ")
        while True:
            line = self.rfile.readline()
            if not line:
                return
            while line.startswith(bytes([IAC])):  # the client's answers to the options
                srv.replies.append(line[:3])
                line = line[3:]
            text = line.decode().rstrip("\r\n")
            srv.lines.append(text)
            local = text.replace(deploy.REMOTE_DIR, str(srv.root)).replace(
                deploy.ARM_FIFO, str(srv.tmp / "asmc-arm")
            )
            out = subprocess.run(
                ["sh", "-c", local],
                capture_output=True,
                cwd=srv.tmp,
                env={"PATH": f"{srv.bin}:/usr/bin:/bin", "PROCS": str(srv.procs)},
            ).stdout
            self.wfile.write(line.replace(b"\n", b"\r\n") + out.replace(b"\n", b"\r\n") + b"# ")


def _serve(server):
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


@pytest.fixture
def fake_drone(tmp_path):
    root = tmp_path / "data_video"
    root.mkdir()
    auth = DummyAuthorizer()
    auth.add_anonymous(str(root), perm="elradfmw")
    handler = type("Handler", (FTPHandler,), {"authorizer": auth})
    ftp = FTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=ftp.serve_forever, kwargs={"timeout": 0.1}, daemon=True).start()
    shell = socketserver.ThreadingTCPServer(("127.0.0.1", 0), Shell)
    shell.daemon_threads = True
    shell.lines, shell.replies = [], []
    shell.root, shell.tmp = root, tmp_path
    shell.bin, shell.procs = tmp_path / "bin", tmp_path / "procs"
    shell.bin.mkdir()
    shell.procs.mkdir()
    for name, body in FAKE_TOOLS.items():
        (shell.bin / name).write_text(f"#!/bin/sh\n{body}\n")
        (shell.bin / name).chmod(0o755)
    _serve(shell)
    yield root, ftp.socket.getsockname()[1], shell
    ftp.close_all()
    shell.shutdown()
    shell.server_close()
    for p in shell.procs.iterdir():  # the test's own firmware processes
        with contextlib.suppress(ValueError, ProcessLookupError):
            os.kill(int(p.read_text()), 9)


def _commands(shell):
    """The commands the client sent, without the status marker it appends."""
    return [re.sub(r';? echo "@@asmc-status \$\?@@"$', "", line) for line in shell.lines]


def test_deploy_uploads_checks_stops_the_old_firmware_then_starts_the_new(fake_drone, tmp_path):
    root, ftp_port, shell = fake_drone
    binary = tmp_path / "asmc-firmware"
    binary.write_bytes(FIRMWARE + bytes(range(256)) * 1000)
    (root / "asmc-firmware").write_bytes(b"the old firmware")
    old = subprocess.Popen(["sleep", "60"])  # the old firmware, running
    (shell.procs / "asmc-firmware").write_text(str(old.pid))
    try:
        proc = run_cli(
            "deploy",
            "--host",
            "127.0.0.1",
            "--ftp-port",
            ftp_port,
            "--telnet-port",
            shell.server_address[1],
            "--binary",
            binary,
        )
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert old.wait(timeout=10) is not None  # stopped, and waited for
    finally:
        old.kill()
        old.wait()
    assert (root / "asmc-firmware").read_bytes() == binary.read_bytes()
    assert not (root / "asmc-firmware.part").exists()
    sent = _commands(shell)
    assert sent == [deploy.size_command("asmc-firmware")] + deploy.stop_commands(
        "asmc-firmware"
    ) + deploy.start_commands("asmc-firmware")
    assert sent[1].startswith("killall -9 program.elf.respawner.sh program.elf")
    # The old firmware is stopped before the new one replaces it.
    assert sent.index(deploy.stop_commands("asmc-firmware")[1]) < sent.index(
        "mv -f /data/video/asmc-firmware.part /data/video/asmc-firmware"
    )
    assert bytes([IAC, WONT, ECHO]) in shell.replies[0]  # options refused
    new = int((shell.procs / "asmc-firmware").read_text())
    os.kill(new, 0)  # the new firmware runs
    assert stat_fifo(tmp_path / "asmc-arm")


def stat_fifo(path):
    import stat

    return stat.S_ISFIFO(os.stat(path).st_mode)


def test_a_name_with_shell_characters_is_quoted_and_runs_nothing(fake_drone, tmp_path):
    root, ftp_port, shell = fake_drone
    name = "fw;touch${IFS}INJECTED"
    binary = tmp_path / "d" / name
    binary.parent.mkdir()
    binary.write_bytes(FIRMWARE)
    drone = deploy.Drone("127.0.0.1", ftp_port, shell.server_address[1])
    deploy.deploy(drone, binary, log=lambda line: None)
    assert (root / name).read_bytes() == FIRMWARE
    assert not list(tmp_path.rglob("INJECTED"))
    assert f"chmod 755 {shlex.quote('/data/video/' + name)}" in _commands(shell)
    # The case, as text: `;reboot` stays inside the quotes.
    assert "chmod 755 '/data/video/fw;reboot'" in deploy.start_commands("fw;reboot")


@pytest.mark.parametrize("name", ["fw\nquit", "fw\rDELE x", "-rf", " "])
def test_a_name_ftp_or_the_shell_cannot_carry_is_refused(tmp_path, name):
    binary = tmp_path / name
    binary.write_bytes(b"x")
    with pytest.raises(UserError, match="cannot be sent"):
        deploy.deploy(deploy.Drone("127.0.0.1", 9, 9), binary, log=lambda line: None)


def test_a_truncated_upload_acknowledged_with_226_replaces_nothing(fake_drone, tmp_path):
    root, _, shell = fake_drone
    ftp = _serve(_Server(_ftp(root, truncate=True)))
    binary = tmp_path / "asmc-firmware"
    binary.write_bytes(FIRMWARE * 100)
    (root / "asmc-firmware").write_bytes(b"the old firmware")
    drone = deploy.Drone("127.0.0.1", ftp.port, shell.server_address[1], timeout=DEADLINE)
    with pytest.raises(UserError, match="upload is incomplete; nothing was replaced"):
        deploy.deploy(drone, binary, log=lambda line: None)
    assert (root / "asmc-firmware").read_bytes() == b"the old firmware"
    assert _commands(shell) == [deploy.size_command("asmc-firmware")]


def test_a_shell_that_runs_nothing_is_refused(fake_drone, tmp_path):
    root, ftp_port, _ = fake_drone

    def not_found(conn):
        conn.sendall(b"BusyBox\r\n# ")
        for line in conn.makefile("rb"):
            conn.sendall(b"sh: " + line.split()[0] + b": not found\r\n# ")

    shell = _serve(_Server(not_found))
    binary = tmp_path / "asmc-firmware"
    binary.write_bytes(FIRMWARE)
    drone = deploy.Drone("127.0.0.1", ftp_port, shell.port, timeout=DEADLINE)
    start = time.monotonic()
    with pytest.raises(UserError, match="telnet to 127.0.0.1"):
        deploy.deploy(drone, binary, log=lambda line: None)
    assert time.monotonic() - start < 3 * DEADLINE + 6


# --- hostile servers ---------------------------------------------------------------------------


class _Server(socketserver.ThreadingTCPServer):
    """A TCP server on 127.0.0.1 whose every connection is `behaviour(socket)`."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, behaviour):
        def handle(h):
            with contextlib.suppress(OSError):
                behaviour(h.request)

        super().__init__(
            ("127.0.0.1", 0), type("H", (socketserver.BaseRequestHandler,), {"handle": handle})
        )

    @property
    def port(self):
        return self.server_address[1]


def _drip(data, every):
    def behaviour(conn):
        for b in data:
            conn.sendall(bytes([b]))
            time.sleep(every)

    return behaviour


def _endless_banner(conn):
    while True:
        conn.sendall(b"220-welcome, welcome, welcome\r\n" * 100)
        time.sleep(0.01)


def _flood(megabytes):
    def behaviour(conn):
        chunk = b"x" * (1 << 16)
        for _ in range(megabytes * 16):
            conn.sendall(chunk)

    return behaviour


def _ftp(root, truncate=False, close_before_226=False):
    """A minimal FTP server: anonymous login, passive mode, STOR."""

    def behaviour(conn):
        f = conn.makefile("rwb", buffering=0)
        f.write(b"220 fake\r\n")
        data = None
        for line in f:
            cmd, _, arg = line.decode().strip().partition(" ")
            if cmd == "USER":
                f.write(b"331 ok\r\n")
            elif cmd == "PASS":
                f.write(b"230 ok\r\n")
            elif cmd == "TYPE":
                f.write(b"200 ok\r\n")
            elif cmd in ("PASV", "EPSV"):
                data = socket.create_server(("127.0.0.1", 0))
                port = data.getsockname()[1]
                if cmd == "EPSV":
                    f.write(f"229 ok (|||{port}|)\r\n".encode())
                else:
                    f.write(f"227 ok (127,0,0,1,{port >> 8},{port & 255})\r\n".encode())
            elif cmd == "STOR":
                f.write(b"150 go\r\n")
                c, _ = data.accept()
                received = b""
                while chunk := c.recv(65536):
                    received += chunk
                c.close()
                if close_before_226:
                    conn.close()
                    return
                (root / arg).write_bytes(received[: len(received) // 2] if truncate else received)
                f.write(b"226 done\r\n")
            elif cmd == "QUIT":
                f.write(b"221 bye\r\n")
                return
            else:
                f.write(b"502 no\r\n")

    return behaviour


def _close_after_banner(conn):
    conn.sendall(b"220 fake\r\n")


@pytest.mark.parametrize(
    "ftp_behaviour,needle",
    [
        (lambda root: _close_after_banner, "closed the connection"),
        (lambda root: _ftp(root, close_before_226=True), "FTP to 127.0.0.1"),
        (lambda root: _drip(b"220 welcome to the drone\r\n", 0.3), "no complete answer within"),
        (lambda root: _endless_banner, "no complete answer within"),
    ],
)
def test_a_hostile_ftp_server_is_one_line_within_the_deadline(tmp_path, ftp_behaviour, needle):
    ftp = _serve(_Server(ftp_behaviour(tmp_path)))
    binary = tmp_path / "asmc-firmware"
    binary.write_bytes(FIRMWARE)
    start = time.monotonic()
    with pytest.raises(UserError, match=needle) as e:
        deploy.deploy(
            deploy.Drone("127.0.0.1", ftp.port, 9, timeout=DEADLINE), binary, log=lambda line: None
        )
    assert time.monotonic() - start < DEADLINE + 1.5
    assert "\n" not in str(e.value)
    ftp.shutdown()


@pytest.mark.parametrize(
    "telnet_behaviour,needle,limit",
    [
        (_drip(b"BusyBox built-in shell\r\n# ", 0.3), "no complete answer within", DEADLINE + 1.5),
        (_flood(8), "more than", 5.0),
        (_flood(32), "more than", 5.0),
    ],
)
def test_a_hostile_telnet_is_one_line_within_the_deadline(
    fake_drone, tmp_path, telnet_behaviour, needle, limit
):
    _, ftp_port, _ = fake_drone
    shell = _serve(_Server(telnet_behaviour))
    binary = tmp_path / "asmc-firmware"
    binary.write_bytes(FIRMWARE)
    drone = deploy.Drone("127.0.0.1", ftp_port, shell.port, timeout=DEADLINE)
    deploy.upload(drone, binary)  # the FTP step is the well-behaved drone's
    start = time.monotonic()
    with pytest.raises(UserError, match=needle):
        deploy._shell(drone, [("true", deploy._succeeded)], log=lambda line: None)
    assert time.monotonic() - start < limit
    shell.shutdown()


def test_ports_are_validated(capsys):
    with pytest.raises(UserError, match="1-65535"):
        deploy.Drone("127.0.0.1", 70000, 23)
    try:
        status = cli.main(["deploy", "--ftp-port", "70000"])
    except SystemExit as exc:
        status = exc.code
    assert status == 2 and "1-65535" in capsys.readouterr().err


def test_deploy_refuses_a_missing_binary_and_an_unreachable_drone(tmp_path):
    proc = run_cli("deploy", "--host", "127.0.0.1", "--binary", tmp_path / "nothing")
    assert proc.returncode == 2 and "nothing: no firmware" in proc.stderr
    binary = tmp_path / "asmc-firmware"
    binary.write_bytes(b"\x7fELF")
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = run_cli("deploy", "--host", "127.0.0.1", "--ftp-port", port, "--binary", binary)
    assert proc.returncode == 2 and f"FTP to 127.0.0.1:{port} failed" in proc.stderr


def _ftp_silent_after_upload(conn):
    """Takes the whole upload, then never answers 226."""
    f = conn.makefile("rwb", buffering=0)
    f.write(b"220 fake\r\n")
    data = None
    for line in f:
        cmd = line.decode().split(" ")[0].strip()
        if cmd == "PASV":
            data = socket.create_server(("127.0.0.1", 0))
            port = data.getsockname()[1]
            f.write(f"227 ok (127,0,0,1,{port >> 8},{port & 255})\r\n".encode())
        elif cmd == "STOR":
            f.write(b"150 go\r\n")
            c, _ = data.accept()
            while c.recv(65536):
                pass
            time.sleep(60)  # the 226 never comes
            return
        else:
            f.write(b"200 ok\r\n" if cmd != "USER" else b"331 ok\r\n")


def test_an_ftp_server_that_never_confirms_the_upload_is_one_line_within_the_deadline(tmp_path):
    ftp = _serve(_Server(_ftp_silent_after_upload))
    binary = tmp_path / "asmc-firmware"
    binary.write_bytes(FIRMWARE)
    start = time.monotonic()
    with pytest.raises(UserError, match="no complete answer within") as e:
        deploy.upload(deploy.Drone("127.0.0.1", ftp.port, 9, timeout=DEADLINE), binary)
    assert time.monotonic() - start < DEADLINE + 1.5
    assert "\n" not in str(e.value)
    ftp.shutdown()


def _prompt_then(reply):
    """A shell that greets with its prompt, reads one command, then `reply(conn)`."""

    def behaviour(conn):
        conn.sendall(b"BusyBox\r\n# ")
        conn.recv(4096)
        reply(conn)

    return behaviour


@pytest.mark.parametrize(
    "reply,needle",
    [
        (lambda conn: _drip(b"true\r\n@@asmc-status 0@@\r\n# ", 0.3)(conn), "no complete answer"),
        (lambda conn: conn.close(), "closed the telnet connection"),
        (lambda conn: _flood(8)(conn), "more than"),
    ],
)
def test_a_command_whose_answer_drips_stops_or_floods_is_one_line_within_the_deadline(
    fake_drone, reply, needle
):
    """The greeting is fine; the answer to the first command is not."""
    _, ftp_port, _ = fake_drone
    shell = _serve(_Server(_prompt_then(reply)))
    drone = deploy.Drone("127.0.0.1", ftp_port, shell.port, timeout=DEADLINE)
    start = time.monotonic()
    with pytest.raises(UserError, match=f"failed at `true`: .*{needle}") as e:
        deploy._shell(drone, [("true", deploy._succeeded)], log=lambda line: None)
    assert time.monotonic() - start < DEADLINE + 1.5
    assert "\n" not in str(e.value)
    shell.shutdown()


def test_a_firmware_that_does_not_stop_is_not_replaced(fake_drone, tmp_path, monkeypatch):
    """killall reports success but kills nothing: the old firmware still runs after the wait,
    so the upload is never renamed over it."""
    root, ftp_port, shell = fake_drone
    monkeypatch.setattr(deploy, "STOP_WAIT", 1)
    (shell.bin / "killall").write_text("#!/bin/sh\nexit 0\n")
    (root / "asmc-firmware").write_bytes(b"the old firmware")
    old = subprocess.Popen(["sleep", "60"])
    (shell.procs / "asmc-firmware").write_text(str(old.pid))
    binary = tmp_path / "asmc-firmware"
    binary.write_bytes(FIRMWARE)
    drone = deploy.Drone("127.0.0.1", ftp_port, shell.server_address[1], timeout=5)
    try:
        with pytest.raises(UserError, match=r"`killall asmc-firmware .* failed with status 1"):
            deploy.deploy(drone, binary, log=lambda line: None)
        assert old.poll() is None  # still running, and still the old file on disk
    finally:
        old.kill()
        old.wait()
    assert (root / "asmc-firmware").read_bytes() == b"the old firmware"
    assert not any(c.startswith("mv ") for c in _commands(shell))

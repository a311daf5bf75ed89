"""`asmcgen deploy` against a fake drone that the test starts on 127.0.0.1: an FTP server rooted
like the drone's /data/video, and a telnet-style shell that negotiates options the way telnetd
does and records every command. Never a real address."""

import socketserver
import threading

import pytest

from asmcgen import deploy

from conftest import run_cli

pyftpdlib = pytest.importorskip("pyftpdlib")
from pyftpdlib.authorizers import DummyAuthorizer  # noqa: E402
from pyftpdlib.handlers import FTPHandler  # noqa: E402
from pyftpdlib.servers import FTPServer  # noqa: E402

IAC, DO, WILL = 255, 253, 251
ECHO, SUPPRESS_GO_AHEAD = 1, 3


class Shell(socketserver.StreamRequestHandler):
    """A root shell: asks for two options (telnetd does), prompts, records lines."""

    def handle(self):
        self.wfile.write(bytes([IAC, DO, ECHO, IAC, WILL, SUPPRESS_GO_AHEAD]))
        self.wfile.write(b"\r\n\r\nBusyBox v1.14.0 (fake) built-in shell (ash)\r\n# ")
        while True:
            line = self.rfile.readline()
            if not line:
                return
            while line.startswith(bytes([IAC])):       # the client's answers to the options
                self.server.replies.append(line[:3])
                line = line[3:]
            self.server.commands.append(line.decode().rstrip("\r\n"))
            self.wfile.write(line.replace(b"\n", b"\r\n") + b"# ")


@pytest.fixture
def fake_drone(tmp_path):
    root = tmp_path / "data_video"
    root.mkdir()
    auth = DummyAuthorizer()
    auth.add_anonymous(str(root), perm="elradfmw")
    handler = type("Handler", (FTPHandler,), {"authorizer": auth})
    ftp = FTPServer(("127.0.0.1", 0), handler)
    shell = socketserver.ThreadingTCPServer(("127.0.0.1", 0), Shell)
    shell.daemon_threads = True
    shell.commands, shell.replies = [], []
    threads = [threading.Thread(target=ftp.serve_forever, kwargs={"timeout": 0.1}, daemon=True),
               threading.Thread(target=shell.serve_forever, daemon=True)]
    for t in threads:
        t.start()
    yield root, ftp.socket.getsockname()[1], shell
    ftp.close_all()
    shell.shutdown()
    shell.server_close()


def test_deploy_uploads_then_stops_the_autopilot_and_starts_the_firmware(fake_drone, tmp_path):
    root, ftp_port, shell = fake_drone
    binary = tmp_path / "asmc-firmware"
    binary.write_bytes(bytes(range(256)) * 1000)
    proc = run_cli("deploy", "--host", "127.0.0.1", "--ftp-port", ftp_port,
                   "--telnet-port", shell.server_address[1], "--binary", binary)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (root / "asmc-firmware").read_bytes() == binary.read_bytes()
    assert not (root / "asmc-firmware.part").exists()
    assert shell.commands == deploy.start_commands("asmc-firmware")
    assert shell.commands[0] == "killall -9 program.elf.respawner.sh program.elf"
    assert shell.commands[-1].startswith("/data/video/asmc-firmware <> /tmp/asmc-arm")
    assert bytes([IAC, 252, ECHO]) in shell.replies[0]     # WONT echo: options refused


def test_deploy_refuses_a_missing_binary_and_an_unreachable_drone(tmp_path):
    proc = run_cli("deploy", "--host", "127.0.0.1", "--binary", tmp_path / "nothing")
    assert proc.returncode == 2 and "nothing: no firmware" in proc.stderr
    binary = tmp_path / "asmc-firmware"
    binary.write_bytes(b"\x7fELF")
    import socket
    with socket.socket() as s:        # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = run_cli("deploy", "--host", "127.0.0.1", "--ftp-port", port, "--binary", binary)
    assert proc.returncode == 2 and f"FTP to 127.0.0.1:{port} failed" in proc.stderr

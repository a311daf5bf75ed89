"""The syscall audit of firmware_stub/README.md: the drone HAL of the armhf build, relinked with
-Wl,--wrap=ioctl to gpio_shim.c, runs 400 ticks under `qemu-arm -r 2.6.32.9 -strace` against
two ptys answered by a minimal stand-in of the boards; prints each syscall and its count.

    python firmware_stub/audit/syscalls.py      (from the repository root, PYTHONPATH=$PWD)

Not a test and not the virtual drone (asmcgen/vdrone/): the stand-in answers the handshake
bytes and streams level frames, nothing more.
"""

import collections
import os
import re
import select
import struct
import subprocess
import tempfile
import time
import tty
from pathlib import Path

from asmcgen import firmware, laws
from asmcgen.config import shipped_config_path


def frame(seq):
    w = [0x3A, seq, 2048, 2048, 2560, 0, 0, 0, 300, 310, 0x8000 | 880] + [0] * 18
    return struct.pack("<30H", *w, sum(w[1:29]) & 0xFFFF)


def main():
    work = Path(tempfile.mkdtemp(prefix="asmc-audit-"))
    build = firmware.build(laws.load_config(shipped_config_path("ardrone2")), "ardrone2",
                           work / "build")
    shim = work / "gpio_shim.o"
    subprocess.run([build.target.cc, *build.target.cflags, "-c",
                    str(Path(__file__).with_name("gpio_shim.c")), "-o", str(shim)], check=True)
    binary = firmware.relink_wrapped(build, [shim], work / "fw-gpio", wrapped=("ioctl",))
    (work / "gpio").write_bytes(b"")
    mm, ms = os.openpty()
    nm, ns = os.openpty()
    tty.setraw(mm)
    tty.setraw(nm)
    rd, wr = os.pipe()
    trace = work / "strace.txt"
    cmd = [*build.target.runner, "-strace", str(binary), "--motors", os.ttyname(ms),
           "--navboard", os.ttyname(ns), "--gpio", str(work / "gpio"), "--lock",
           str(work / "lock"), "--ticks", "400"]
    with open(trace, "w") as err:
        p = subprocess.Popen(cmd, stdin=rd, stderr=err)
        streaming, seq, due, t0 = False, 0, 0.0, time.time()
        while p.poll() is None and time.time() - t0 < 60:
            ready, _, _ = select.select([mm, nm], [], [], 0.001)
            if mm in ready:
                for b in os.read(mm, 4096):   # speed packets start 0b001: no reply
                    if b == 0xE0:
                        os.write(mm, b"\xe0\x00")
                    elif b == 0xA0 or 1 <= b <= 4:
                        os.write(mm, bytes([b]))
            if nm in ready:
                for b in os.read(nm, 4096):
                    if b == 1:
                        streaming, due = True, time.time()
                    elif b == 2:
                        streaming = False
            if streaming and time.time() >= due:
                os.write(nm, frame(seq & 0xFFFF))
                seq, due = seq + 1, due + 0.005
                if seq == 250:
                    os.write(wr, b"a\n")
    names = collections.Counter(m.group(1) for line in trace.read_text(errors="replace").splitlines()
                                if (m := re.match(r"\d+ (?:Unknown syscall )?(\w+)", line)))
    print(f"exit status {p.returncode}; {trace}")
    for name, n in names.most_common():
        print(f"{n:6d} {name}")


if __name__ == "__main__":
    main()

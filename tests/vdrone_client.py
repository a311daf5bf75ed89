"""A small client of the virtual drone written from the facts (ardrone2.md), standing in for a
firmware: it speaks the interposer's protocol itself and drives the boards through the same
pseudo-terminals, so the emulator's boards are checked against an implementation of their own.

python vdrone_client.py MOTORS NAVBOARD MODE [PWM1 PWM2 PWM3 PWM4] -> JSON on stdout
"""

import contextlib
import json
import os
import select
import struct
import sys
import termios
import tty

REQUEST = struct.Struct("<iiiiq")
REPLY = struct.Struct("<iiq")
FD = int(os.environ["VDRONE_FD"])
now = 0


def call(op, a=0, b=0, t=0):
    global now
    os.write(FD, REQUEST.pack(op, a, b, 0, t))
    data = b""
    while len(data) < REPLY.size:
        data += os.read(FD, REPLY.size - len(data))
    status, value, now = REPLY.unpack(data)
    return status, value


def gpio_write(pin, value):
    return call(4, pin, value)[0]


def advance(dt_s, until=False):
    call(5, int(until), 0, now + int(dt_s * 1e9))


def port(path):
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    tty.setraw(fd)
    attrs = termios.tcgetattr(fd)
    attrs[2] |= termios.CLOCAL | termios.CREAD
    termios.tcsetattr(fd, termios.TCSANOW, attrs)
    return fd


def read_reply(fd, n, timeout=0.05):
    got = b""
    end = now + int(timeout * 1e9)
    while len(got) < n and now < end:
        p = select.poll()
        p.register(fd, select.POLLIN)
        if p.poll(0):
            got += os.read(fd, n - len(got))
            continue
        call(5, 1, 0, end)
    return got


def speed(pwm):
    v = 1 << 37
    for p, s in zip(pwm, (28, 19, 10, 1)):
        v |= (p & 0x1FF) << s
    return v.to_bytes(5, "big")


def main():
    motors, navboard, mode = sys.argv[1:4]
    pwm = [int(x) for x in sys.argv[4:8]] or [0, 0, 0, 0]
    out = {"replies": []}
    call(1, os.getpid())
    m = port(motors)
    n = port(navboard)
    selects = (171, 172, 173, 174)
    gpio_write(175, 0)
    advance(2.0)
    gpio_write(175, 1)
    for p in selects:
        gpio_write(p, 1)
    for k, p in enumerate(selects):
        gpio_write(p, 0)
        os.write(m, bytes((0xE0,)))
        out["replies"].append(read_reply(m, 2).hex())
        address = k + 1 if mode != "wrong-address" else 4 - k
        os.write(m, bytes((address,)))
        out["replies"].append(read_reply(m, 1).hex())
        gpio_write(p, 1)
    for p in selects:
        gpio_write(p, 0)
    for _ in range(5):
        os.write(m, bytes((0xA0,)))
        out["replies"].append(read_reply(m, 1).hex())
    gpio_write(175, 0)
    gpio_write(175, 1)
    if mode != "no-stop":
        os.write(n, bytes((0x02,)))
        advance(0.02)
        while True:
            try:
                if not os.read(n, 4096):
                    break
            except BlockingIOError:
                break
    os.write(n, bytes((0x01,)))
    frames = b""
    cutout = []
    for _ in range(int(os.environ.get("CLIENT_TICKS", "200"))):
        os.write(m, speed(pwm))
        with contextlib.suppress(BlockingIOError):
            frames += os.read(n, 4096)
        cutout.append(call(3, 176)[1])
        advance(0.005)
    out["frames"] = frames.hex()
    out["cutout"] = cutout
    print(json.dumps(out))


if __name__ == "__main__":
    main()

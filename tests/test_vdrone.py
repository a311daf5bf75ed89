"""The virtual AR.Drone 2.0 (asmcgen/vdrone): its boards against a client written from the
facts (tests/vdrone_client.py), then the firmware flown on it unchanged (tests/vdrone_firmware*)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from asmcgen import laws
from asmcgen.config import shipped_config_path
from asmcgen.vdrone import facts
from asmcgen.vdrone.emulator import Event, VirtualDrone
from asmcgen.vdrone.motorboard import decode_speed, encode_speed
from asmcgen.vdrone.navboard import parse_frame
from asmcgen.vdrone.plant import Bench, Plant

ROOT = Path(__file__).resolve().parents[1]
CLIENT = Path(__file__).with_name("vdrone_client.py")
VEHICLE = laws.load_config(shipped_config_path("ardrone2")).vehicle


def client_flight(tmp_path, mode="ok", pwm=(330, 330, 330, 330), events=(), ticks=200,
                  bench=True):
    drone = VirtualDrone(VEHICLE, tmp_path, bench=Bench() if bench else None, events=events,
                         duration=10.0)
    cmd = [sys.executable, str(CLIENT), str(drone.motor_path), str(drone.nav_path), mode,
           *map(str, pwm)]
    import os
    out_path = tmp_path / "client.json"
    with open(out_path, "w") as out:
        env = {**os.environ, "CLIENT_TICKS": str(ticks)}
        drone_fly = drone.fly
        # The client prints its JSON on stdout; the emulator sends the firmware's to /dev/null,
        # so it writes through a shell redirection.
        run = drone_fly(["sh", "-c", f'exec "$0" "$@" > {out_path}', *cmd], env_extra=env,
                        stop_at_end=False)
    drone.close()
    return run, json.loads(out_path.read_text())


# -- the boards, against the client ------------------------------------------------------------
def test_motor_board_answers_the_init_of_the_facts(tmp_path):
    run, out = client_flight(tmp_path, ticks=40)
    assert run.returncode == 0, run.stderr
    assert run.errors == []
    # 0xE0 -> E0 00, the address -> one byte, each 0xA0 -> one byte (fact: ardrone2.md)
    assert out["replies"] == ["e000", "01", "e000", "02", "e000", "03", "e000", "04",
                              *["a0"] * 5]
    assert run.motor.init_log == ["cut-out reset", *[x for m in range(1, 5) for x in (
        f"motor {m} 0xE0", f"motor {m} address {m}")], *["0xA0"] * 5, "start pulse"]
    assert run.motor.started
    # the speed packets reached the rotors, and pin 176 reads "not tripped" after the init
    assert run.samples["pwm1"][-1] == 330
    assert set(out["cutout"]) == {1 - facts.CUTOUT_TRIPPED_LEVEL}


def test_motor_board_refuses_a_wrong_address(tmp_path):
    run, _ = client_flight(tmp_path, mode="wrong-address", ticks=20)
    assert any("motor 1 (select pin 171) given address 4" in e for e in run.errors)


def test_navboard_needs_a_stop_before_the_start(tmp_path):
    run, _ = client_flight(tmp_path, mode="no-stop", ticks=10)
    assert any("start 0x01 without a stop 0x02" in e for e in run.errors)


def frames_of(hexdata: str) -> list[dict]:
    data = bytes.fromhex(hexdata)
    start = data.index(bytes((0x3A, 0x00)))
    data = data[start:]
    return [parse_frame(data[i:i + 60]) for i in range(0, len(data) - 59, 60)]


def test_navboard_frames_follow_the_table(tmp_path):
    run, out = client_flight(tmp_path, pwm=(0, 0, 0, 0), ticks=60)
    frames = frames_of(out["frames"])
    assert len(frames) >= 50
    assert all(f["size"] == 0x3A and f["checksum_ok"] for f in frames)
    seq = [f["seq"] for f in frames]
    assert np.all(np.diff(seq) == 1)
    acc = np.array([f["acc"] for f in frames], dtype=float)
    # Level and still on the bench: 1 g up on raw z, nothing on x and y (raw x forward,
    # y left, z up; neutral 2048, 512 LSB/g), within bias and noise.
    assert np.allclose(acc.mean(axis=0), [2048, 2048, 2048 + 512 * VEHICLE.g / facts.G0],
                       atol=12)
    gyro = np.array([f["gyro"] for f in frames], dtype=float)
    assert np.all(np.abs(gyro.mean(axis=0)) < 40)        # biases only: the bench is still
    # Sonar on the bench at 1 m: 1 / 0.00047 + 880 counts, bit 15 on the frames with an echo.
    echoes = [f["sonar"] for f in frames if f["sonar"] & 0x8000]
    assert echoes and all(abs((s & 0x7FFF) - (1 / 0.00047 + 880)) < 15 for s in echoes)
    assert any(not f["sonar"] & 0x8000 for f in frames)
    # Pressure with its two low bytes swapped back, temperature likewise: the raw BMP180 values.
    assert abs(frames[0]["pressure"] - facts.BMP180_UP) <= 2
    assert frames[0]["pressure_temp"] == facts.BMP180_UT


def test_blocked_motor_trips_the_cutout(tmp_path):
    run, out = client_flight(tmp_path, events=[Event(0.5, "block-motor", 3, after="init")],
                             ticks=200)
    assert out["cutout"][0] != facts.CUTOUT_TRIPPED_LEVEL
    assert out["cutout"][-1] == facts.CUTOUT_TRIPPED_LEVEL
    assert run.samples["pwm1"][-1] == 0          # the flip-flop cuts every motor


def test_speed_packet_bit_layout():
    # 001aaaaa aaaabbbb bbbbbccc ccccccdd ddddddd0 with a=1, b=2, c=3, d=511 (fact: ardrone2.md)
    bits = "001" + f"{1:09b}" + f"{2:09b}" + f"{3:09b}" + f"{511:09b}" + "0"
    packet = int(bits, 2).to_bytes(5, "big")
    assert decode_speed(packet) == (1, 2, 3, 511)
    assert encode_speed((1, 2, 3, 511)) == packet


def test_plant_torques_follow_the_board_positions():
    p = Plant(VEHICLE)
    hover = VEHICLE.m * VEHICLE.g / 4
    def torque(d):
        return p.body_torque(hover + np.array(d, dtype=float))
    # Right side (2 front-right, 3 rear-right) up: right wing rises, a negative roll (x fwd).
    assert torque([0, 0.1, 0.1, 0])[0] < 0 and abs(torque([0, 0.1, 0.1, 0])[1]) < 1e-12
    # Rear pair (3, 4) up: nose goes down, a positive pitch about +y (left).
    assert torque([0, 0, 0.1, 0.1])[1] > 0 and abs(torque([0, 0, 0.1, 0.1])[0]) < 1e-12
    # Clockwise pair (1, 3) up: their reaction turns the body counter-clockwise (+z, nose left).
    assert torque([0.1, 0, 0.1, 0])[2] > 0


def test_plant_hovers_at_the_pwm_of_the_facts():
    p = Plant(VEHICLE)
    p.on_ground = False
    p.p = np.array([0.0, 0.0, 1.0])
    p.omega = p.speed_of_pwm(np.full(4, facts.PWM_HOVER))
    for _ in range(400):
        p.step(0.0025, np.full(4, float(facts.PWM_HOVER)))
    assert abs(p.p[2] - 1.0) < 1e-6 and np.all(np.abs(p.w) < 1e-9)


def test_emulator_imports_nothing_from_the_firmware():
    for path in (ROOT / "asmcgen" / "vdrone").glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                names = [node.module or ""] + [a.name for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            # the build of the firmware (fly.prepare) is the contract's, nothing of its source
            assert not any("firmware_stub" in n or n == "pil" for n in names), path
    text = (ROOT / "asmcgen" / "vdrone" / "shim.c").read_text()
    assert "firmware_stub" not in text and '#include "' not in text


# -- the interposer, with a probe making the contract's system calls -----------------------------
def probe_flight(tmp_path, binary, preload=None, strip=False, runner=(), extra=(), hang=30.0):
    drone = VirtualDrone(VEHICLE, tmp_path, duration=30.0, strip_nonblock=strip,
                         hang_timeout=hang)
    out_path = tmp_path / "probe.txt"
    cmd = [*runner, str(binary), str(drone.motor_path), str(drone.nav_path), str(drone.gpio_path),
           *extra]
    run = drone.fly(["sh", "-c", f'exec "$0" "$@" > {out_path}', *cmd], preload=preload,
                    stop_at_end=False)
    drone.close()
    text = out_path.read_text().split() if out_path.is_file() else []
    return run, dict(kv.split("=") for kv in text)


def check_probe(run, out):
    assert run.returncode == 0, run.stderr
    assert int(out["write"]) == 0
    assert float(out["slept"]) == pytest.approx(2.0, abs=1e-9)     # a virtual 2 s
    assert int(out["reply_poll"]) == 1 and out["reply"] == "e000" and int(out["n"]) == 2
    # the reply came after the board's latency, not after the poll's timeout
    assert 0 < float(out["reply_wait"]) < 0.005
    # 175 held low 2 s then high: the flip-flop is reset, 176 reads "not tripped"
    assert int(out["rd"]) == 0 and int(out["cutout"]) == 1 - facts.CUTOUT_TRIPPED_LEVEL
    assert int(out["idle_poll"]) == 0
    assert float(out["idle_wait"]) == pytest.approx(0.030, abs=1e-6)
    assert [e.pin for e in run.gpio.events[:6]] == [175, 175, 171, 172, 173, 174]


@pytest.fixture(scope="module")
def probe_host(tmp_path_factory):
    out = tmp_path_factory.mktemp("probe") / "probe"
    subprocess.run(["gcc", "-O1", "-o", str(out), str(Path(__file__).with_name("vdrone_probe.c"))],
                   check=True)
    return out


def test_interposer_virtualises_clock_poll_and_gpio(tmp_path, probe_host):
    from asmcgen.vdrone import shim
    run, out = probe_flight(tmp_path, probe_host, preload=shim.host_preload())
    check_probe(run, out)
    assert int(out["nonblock"]) == 1


def test_interposer_strips_nonblock_from_the_navboard(tmp_path, probe_host):
    from asmcgen.vdrone import shim
    run, out = probe_flight(tmp_path, probe_host, preload=shim.host_preload(), strip=True)
    check_probe(run, out)
    assert int(out["nonblock"]) == 0


def test_a_read_loop_without_poll_hangs_on_the_stripped_port(tmp_path, probe_host):
    """Issue 10, item 3: `while (read(...) > 0)` on a port that ignores O_NONBLOCK never ends;
    the emulator sees the firmware stop making system calls."""
    from asmcgen.vdrone import shim
    run, _ = probe_flight(tmp_path, probe_host, preload=shim.host_preload(), strip=True,
                          extra=("naive",), hang=1.0)
    assert any("firmware hung" in e for e in run.errors)


def test_interposer_wraps_a_static_arm_link_under_qemu(tmp_path):
    from asmcgen.targets import TARGETS
    from asmcgen.vdrone import shim
    t = TARGETS["ardrone2"]
    exe = tmp_path / "probe-arm"
    wrap = ",".join(f"--wrap={s}" for s in shim.WRAPPED)
    subprocess.run([t.cc, *t.cflags, "-O1", "-static", f"-Wl,{wrap}", "-o", str(exe),
                    str(Path(__file__).with_name("vdrone_probe.c")), str(shim.wrap_object(t))],
                   check=True)
    run, out = probe_flight(tmp_path, exe, runner=t.runner)
    check_probe(run, out)

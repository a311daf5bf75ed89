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
from asmcgen.codegen.render import OUTPUT_MARKER
from asmcgen.config import shipped_config_path
from asmcgen.vdrone import facts
from asmcgen.vdrone.emulator import Event, VirtualDrone
from asmcgen.vdrone.motorboard import decode_speed, encode_speed
from asmcgen.vdrone.navboard import parse_frame
from asmcgen.vdrone.plant import Bench, Plant

ROOT = Path(__file__).resolve().parents[1]
CLIENT = Path(__file__).with_name("vdrone_client.py")
CFG = laws.load_config(shipped_config_path("ardrone2"))
VEHICLE = CFG.vehicle


def client_flight(tmp_path, mode="ok", pwm=(330, 330, 330, 330), events=(), ticks=200, bench=True):
    # A stiff mount: the drone stays within 0.2 mm of 1 m whatever the rotors do.
    stiff = Bench(stiffness=2e4, damping=130.0)
    drone = VirtualDrone(
        VEHICLE, tmp_path, bench=stiff if bench else None, events=events, duration=10.0
    )
    cmd = [
        sys.executable,
        str(CLIENT),
        str(drone.motor_path),
        str(drone.nav_path),
        mode,
        *map(str, pwm),
    ]
    out_path = tmp_path / "client.json"
    # The client prints its JSON on stdout; the emulator sends a firmware's to /dev/null, so it
    # writes through a shell redirection.
    run = drone.fly(
        ["sh", "-c", f'exec "$0" "$@" > {out_path}', *cmd],
        env_extra={"CLIENT_TICKS": str(ticks)},
        stop_at_end=False,
    )
    drone.close()
    return run, json.loads(out_path.read_text())


# -- the boards, against the client ------------------------------------------------------------
def test_motor_board_answers_the_init_of_the_facts(tmp_path):
    run, out = client_flight(tmp_path, ticks=40)
    assert run.returncode == 0, run.stderr
    assert run.errors == []
    # 0xE0 -> E0 00, the address -> one byte, each 0xA0 -> one byte (fact: ardrone2.md)
    assert out["replies"] == ["e000", "01", "e000", "02", "e000", "03", "e000", "04", *["a0"] * 5]
    assert run.motor.init_log == [
        "cut-out reset",
        *[x for m in range(1, 5) for x in (f"motor {m} 0xE0", f"motor {m} address {m}")],
        *["0xA0"] * 5,
        "start pulse",
    ]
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
    return [parse_frame(data[i : i + 60]) for i in range(0, len(data) - 59, 60)]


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
    assert np.allclose(acc.mean(axis=0), [2048, 2048, 2048 + 512 * VEHICLE.g / facts.G0], atol=12)
    gyro = np.array([f["gyro"] for f in frames], dtype=float)
    assert np.all(np.abs(gyro.mean(axis=0)) < 40)  # biases only: the bench is still
    # Sonar on the bench at 1 m: 1 / 0.00047 + 880 counts, bit 15 on the frames with an echo.
    echoes = [f["sonar"] for f in frames if f["sonar"] & 0x8000]
    assert echoes and all(abs((s & 0x7FFF) - (1 / 0.00047 + 880)) < 15 for s in echoes)
    assert any(not f["sonar"] & 0x8000 for f in frames)
    # Pressure with its two low bytes swapped back, temperature likewise: the raw BMP180 values.
    assert abs(frames[0]["pressure"] - facts.BMP180_UP) <= 2
    assert frames[0]["pressure_temp"] == facts.BMP180_UT


def test_blocked_motor_trips_the_cutout(tmp_path):
    run, out = client_flight(
        tmp_path, events=[Event(0.5, "block-motor", 3, after="init")], ticks=200
    )
    assert out["cutout"][0] != facts.CUTOUT_TRIPPED_LEVEL
    assert out["cutout"][-1] == facts.CUTOUT_TRIPPED_LEVEL
    assert run.samples["pwm1"][-1] == 0  # the flip-flop cuts every motor


def test_speed_packet_bit_layout():
    # 001aaaaa aaaabbbb bbbbbccc ccccccdd ddddddd0 with a=1, b=2, c=3, d=511 (fact: ardrone2.md)
    bits = "001" + f"{1:09b}" + f"{2:09b}" + f"{3:09b}" + f"{511:09b}" + "0"
    packet = int(bits, 2).to_bytes(5, "big")
    assert decode_speed(packet) == (1, 2, 3, 511)
    assert encode_speed((1, 2, 3, 511)) == packet


def test_motors_stop_when_the_speed_packets_stop():
    from asmcgen.vdrone.gpio import Gpio
    from asmcgen.vdrone.motorboard import MotorBoard

    board = MotorBoard(Gpio())
    board.started, board.tripped = True, False
    board.receive(0, encode_speed((300, 301, 302, 303)))
    assert board.pwm_at(int(0.05e9)) == (300, 301, 302, 303)
    assert board.pwm_at(int((facts.SPEED_TIMEOUT_S + 0.001) * 1e9)) == (0, 0, 0, 0)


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


def test_the_plant_flies_the_configurations_thrust_curve():
    """One thrust curve: with a [motors] table, the rotors' steady thrust is the table's."""
    motors = getattr(CFG, "motors", None)
    if motors is None:
        pytest.skip("ardrone2.toml has no [motors] table")
    p = Plant(VEHICLE, motors=motors)
    for pwm in (50, 330, 500):
        assert p.kf * p.speed_of_pwm(pwm) ** 2 == pytest.approx(motors.thrust(pwm), rel=1e-12)


def test_gpio_refuses_mode_0_on_an_output_and_a_floating_select_addresses_nobody():
    """Item 1 as the boards see it: mode 0 turns select 171 into an undriven input; the 0xE0
    sent then reaches no motor and gets no reply."""
    from asmcgen.vdrone.gpio import Gpio
    from asmcgen.vdrone.motorboard import MotorBoard

    gpio = Gpio()
    board = MotorBoard(gpio)
    gpio.on_change = board.on_gpio
    gpio.write(0, 175, 0)
    gpio.write(int(2e9), 175, 1)
    for pin in (172, 173, 174):
        gpio.write(int(2e9), pin, 1)
    assert gpio.direction(int(2e9), 171, facts.MODE_INPUT) == 0
    assert any("mode 0 makes it an undriven input" in e for e in gpio.errors)
    gpio.write(int(2e9), 171, 0)
    board.receive(int(2e9), bytes((facts.CMD_MOTOR_INIT,)))
    assert board.replies == [] and any("no motor selected" in e for e in board.errors)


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
    drone = VirtualDrone(VEHICLE, tmp_path, duration=30.0, strip_nonblock=strip, hang_timeout=hang)
    out_path = tmp_path / "probe.txt"
    cmd = [
        *runner,
        str(binary),
        str(drone.motor_path),
        str(drone.nav_path),
        str(drone.gpio_path),
        *extra,
    ]
    run = drone.fly(
        ["sh", "-c", f'exec "$0" "$@" > {out_path}', *cmd], preload=preload, stop_at_end=False
    )
    drone.close()
    text = out_path.read_text().split() if out_path.is_file() else []
    return run, dict(kv.split("=") for kv in text)


def check_probe(run, out):
    assert run.returncode == 0, run.stderr
    assert int(out["write"]) == 0
    assert float(out["slept"]) == pytest.approx(2.0, abs=1e-9)  # a virtual 2 s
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
    subprocess.run(
        ["gcc", "-O1", "-o", str(out), str(Path(__file__).with_name("vdrone_probe.c"))], check=True
    )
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

    run, _ = probe_flight(
        tmp_path, probe_host, preload=shim.host_preload(), strip=True, extra=("naive",), hang=1.0
    )
    assert any("firmware hung" in e for e in run.errors)


def test_interposer_wraps_a_static_arm_link_under_qemu(tmp_path):
    from asmcgen.targets import TARGETS
    from asmcgen.vdrone import shim

    t = TARGETS["ardrone2"]
    exe = tmp_path / "probe-arm"
    wrap = ",".join(f"--wrap={s}" for s in shim.WRAPPED)
    subprocess.run(
        [
            t.cc,
            *t.cflags,
            "-O1",
            "-static",
            f"-Wl,{wrap}",
            "-o",
            str(exe),
            str(Path(__file__).with_name("vdrone_probe.c")),
            str(shim.wrap_object(t)),
        ],
        check=True,
    )
    run, out = probe_flight(tmp_path, exe, runner=t.emulator)
    check_probe(run, out)


# -- the firmware, unchanged, on the virtual drone -----------------------------------------------
# Each flight starts with the firmware's init; events count from its first speed packet ("init").
# PWM 0 "within 10 control ticks" of a fault: at most 10 speed packets with a non-zero PWM go
# out after the fault begins (the loop sends one per tick).
import vdrone_firmware  # noqa: E402
from asmcgen.vdrone import scenarios  # noqa: E402
from asmcgen.vdrone.fly import fly, prepare  # noqa: E402

ARM = scenarios.ARM_AFTER_INIT_S
FAULT_TICKS = 10


@pytest.fixture(scope="module")
def host_build(tmp_path_factory):
    return vdrone_firmware.build("asmc", "host", tmp_path_factory.mktemp("fw"))


@pytest.fixture(scope="module")
def host_fw(host_build, tmp_path_factory):
    return prepare(host_build, tmp_path_factory.mktemp("fly"))


def stdin(t, data):
    return Event(t, "stdin", data, after="init")


def pwm_between(run, t0, t1):
    t, pwm = run.pwm()
    return pwm[(t >= t0) & (t < t1)]


def nonzero_packets_after(run, t_fault):
    """Speed packets with a non-zero PWM from the fault on, up to the first all-zero one."""
    t, pwm = run.pwm()
    after = pwm[t >= t_fault]
    zero = np.flatnonzero(~after.any(axis=1))
    return int(zero[0]) if zero.size else len(after)


@pytest.fixture(scope="module")
def hover(host_fw, tmp_path_factory):
    return scenarios.fly_hover(host_fw, CFG, tmp_path_factory.mktemp("hover"))


def test_firmware_init_follows_the_facts(hover):
    run = hover.run
    assert run.errors == [], run.errors[:5]
    assert run.motor.init_log == [
        "cut-out reset",
        *[x for m in range(1, 5) for x in (f"motor {m} 0xE0", f"motor {m} address {m}")],
        *["0xA0"] * 5,
        "start pulse",
    ]


def test_firmware_gpio_modes_and_levels(hover):
    """Issue 10, item 1: mode 0 is input. Directions only 1 or 2, once per pin; the cut-out
    reset held low ~2 s; 176 read every tick (item 6); the navboard never held in reset."""
    ev = run_events = hover.run.gpio.events
    dirs = [(e.pin, e.value) for e in ev if e.op == "dir"]
    assert all(mode in (1, 2) for _, mode in dirs)
    assert len({p for p, _ in dirs}) == len(dirs)
    w175 = [e for e in run_events if e.op == "write" and e.pin == 175]
    assert w175[0].value == 0 and w175[1].value == 1 and w175[1].t - w175[0].t >= 1.0e9
    assert all(e.value == 1 for e in ev if e.pin == 177 and e.op == "write")
    reads = [e for e in ev if e.op == "read" and e.pin == 176]
    assert len(reads) >= 0.95 * len(hover.run.packets)


def test_firmware_navboard_start_sequence(hover):
    """Item 6: 0x02 stop, drain, then 0x01 start (0x17 calibration allowed in between)."""
    cmds = [b for _, b in hover.run.nav.commands]
    assert cmds and cmds[0] == 0x02 and 0x01 in cmds
    assert set(cmds[: cmds.index(0x01)]) <= {0x02, 0x17}


def test_firmware_sets_the_ports_raw_at_their_baud_rates(hover):
    """Item 6: raw mode, CLOCAL | CREAD, 115200 baud on the motors, 460800 on the navboard
    (fact: ardrone2.md), as read back from the pseudo-terminals after the init."""
    import termios

    ports = hover.run.port_termios
    for name, baud in (("motors", termios.B115200), ("navboard", termios.B460800)):
        iflag, oflag, cflag, lflag, ispeed, ospeed, _ = ports[name]
        assert cflag & termios.CLOCAL and cflag & termios.CREAD, name
        assert not lflag & (termios.ICANON | termios.ECHO | termios.ISIG), name
        assert not iflag & (termios.ICRNL | termios.IXON | termios.ISTRIP), name
        assert not oflag & termios.OPOST, name
        assert (ispeed, ospeed) == (baud, baud), name


def test_the_binary_flown_is_the_shipped_build(hover, host_build):
    import hashlib

    assert hover.run.exe_sha256 == hashlib.sha256(host_build.binary.read_bytes()).hexdigest()


def test_hover_takes_off_holds_lands_and_disarms(hover):
    """Items 2, 4, 7 together: flown from the firmware's own estimator on raw frames."""
    m = scenarios.hover_metrics(hover)
    assert m["max abs(z - 1 m) in hold (m)"] < scenarios.HOVER_BOUND_M
    assert m["max abs roll, pitch in hold (rad)"] < 0.05
    assert m["height at the end (m)"] == 0.0 and m["PWM at the end"] == 0.0
    log = firmware_log(hover.run)
    assert log["armed"][-1] == 0  # disarmed by the landing, not by us
    assert not any(ev.value == b"d" for _, ev in hover.run.applied if ev.kind == "stdin")


@pytest.fixture(scope="module")
def bench(host_fw, tmp_path_factory):
    return scenarios.fly_bench(
        host_fw,
        CFG,
        tmp_path_factory.mktemp("bench"),
        "case1",
        duration=scenarios.BENCH_SETTLE_S + 3.0,
    )


def test_bench_case1_holds_the_attitude(bench):
    assert bench.run.errors == []
    m = scenarios.bench_metrics(bench)
    assert m["max abs roll (rad)"] < scenarios.BENCH_BOUND_RAD
    assert m["max abs pitch (rad)"] < scenarios.BENCH_BOUND_RAD


KICKS = {
    "roll right wing down": (0, (1.0, 0.0, 0.0)),
    "pitch nose up": (1, (0.0, -1.0, 0.0)),
    "yaw nose right": (2, (0.0, 0.0, -1.0)),
}


@pytest.fixture(scope="module")
def kicked(host_fw, tmp_path_factory):
    events = [stdin(ARM, b"a")]
    for i, (_, rate) in enumerate(KICKS.values()):
        events.append(Event(ARM + 2.0 + 1.5 * i, "kick", rate, after="init"))
    run = fly(
        host_fw,
        CFG,
        tmp_path_factory.mktemp("kick"),
        duration=ARM + 6.5,
        events=events,
        bench=Bench(height=1.0, free=(0, 1, 2)),
    )
    return run


@pytest.mark.parametrize("name", list(KICKS))
def test_signed_response_on_the_board_motors(kicked, name):
    """Items 2 and 7: a right-wing-down roll rate raises 2 and 3, lowers 1 and 4; a nose-up
    pitch rate raises 3 and 4; a nose-right yaw rate speeds up the clockwise 1 and 3; each
    response dominates the other two axes."""
    axis, _ = KICKS[name]
    t_kick = next(
        t for t, ev in kicked.applied if ev.kind == "kick" and tuple(ev.value) == KICKS[name][1]
    )
    before = pwm_between(kicked, t_kick - 0.1, t_kick).mean(axis=0)
    after = pwm_between(kicked, t_kick, t_kick + 0.015).mean(axis=0)
    d = after - before
    roll = d[1] + d[2] - d[0] - d[3]  # right side up
    pitch = d[2] + d[3] - d[0] - d[1]  # rear up
    yaw = d[0] + d[2] - d[1] - d[3]  # clockwise pair up
    resp = np.array([roll, pitch, yaw])
    assert resp[axis] > 0, resp
    assert abs(resp[axis]) > 2 * np.delete(np.abs(resp), axis).max(), resp


def test_props_off_motor_test_runs_each_motor_in_order(host_fw, tmp_path):
    run = fly(host_fw, CFG, tmp_path, duration=8.0, args=("--motor-test",), log=False)
    assert run.returncode == 0 and run.errors == []
    _, pwm = run.pwm()
    on = pwm > 0
    assert not (on.sum(axis=1) > 1).any()  # never two motors at once
    spinning = [int(np.flatnonzero(row)[0]) + 1 for row in on if row.any()]
    order = [m for i, m in enumerate(spinning) if i == 0 or spinning[i - 1] != m]
    assert order == [1, 2, 3, 4]
    for m in range(4):
        ticks = int(on[:, m].sum())
        assert 190 <= ticks <= 210  # about 1 s at 200 Hz each
        assert pwm[on[:, m], m].max() < 100  # a low PWM: props off, but still
    assert not pwm[-1].any()


# The failsafe, one flight: each fault in turn, then a fresh arm ("d" then "a"); the cut-out
# last (the flip-flop stays tripped until the next init).
FAULTS = [
    ("silence", "nav-fault", "silence"),
    ("frozen", "nav-fault", "frozen"),
    ("garbage", "nav-fault", "garbage"),
    ("badsum", "nav-fault", "badsum"),
]
SEGMENT = 2.5  # s per fault: 0.5 s of fault, 1 s latched, then d, a and 1 s armed
FIRST_FAULT = ARM + 1.5
# The first frame after the start command carries this sequence number: the wrap 65535 -> 0
# comes 500 frames (2.5 s) later, 0.5 s after the arm.
SEQ_AT_START = 65536 - 500


@pytest.fixture(scope="module")
def failsafe(host_fw, tmp_path_factory):
    events = [stdin(ARM, b"a")]
    for i, (_, kind, value) in enumerate(FAULTS):
        t = FIRST_FAULT + SEGMENT * i
        events += [
            Event(t, kind, value, after="init"),
            Event(t + 0.5, kind, None, after="init"),
            stdin(t + 1.5, b"d"),
            stdin(t + 1.6, b"a"),
        ]
    t_cut = FIRST_FAULT + SEGMENT * len(FAULTS)
    events.append(Event(t_cut, "block-motor", 2, after="init"))
    return fly(
        host_fw,
        CFG,
        tmp_path_factory.mktemp("failsafe"),
        duration=t_cut + 1.0,
        events=events,
        bench=Bench(height=1.0),
        seq_start=SEQ_AT_START,
    )


def fault_time(run, value):
    return next(t for t, ev in run.applied if ev.value == value)


@pytest.mark.parametrize("name", [f[0] for f in FAULTS])
def test_failsafe_stops_the_motors_within_10_ticks_and_latches(failsafe, name):
    """Item 9 (frozen sequence), silence, garbage, bad checksums."""
    run = failsafe
    t0 = fault_time(run, name)
    assert pwm_between(run, t0 - 0.3, t0 - 0.01).all(), "armed and flying before the fault"
    assert nonzero_packets_after(run, t0) <= FAULT_TICKS
    # latched: the fault ends at t0 + 0.5, the motors stay off until "d" "a" at t0 + 1.5/1.6
    assert not pwm_between(run, t0 + 0.1, t0 + 1.55).any()
    assert pwm_between(run, t0 + 2.0, t0 + 2.4).all(), "a fresh arm restarts the motors"


def test_failsafe_on_the_cutout_line(failsafe):
    """Item 6: a blocked motor trips the cut-out; the firmware reads 176 and stops."""
    run = failsafe
    t0 = next(t for t, ev in run.applied if ev.kind == "block-motor")
    assert pwm_between(run, t0 - 0.3, t0 - 0.01).all()
    assert nonzero_packets_after(run, t0) <= FAULT_TICKS
    assert not pwm_between(run, t0 + 0.1, t0 + 1.0).any()


def test_sequence_wrap_is_not_a_fault(failsafe):
    t, seq = failsafe.frames
    wraps = t[1:][np.diff(seq.astype(int)) < 0]
    t_arm = next(tt for tt, ev in failsafe.applied if ev.kind == "stdin")
    assert wraps.size == 1 and t_arm + 0.2 < wraps[0] < t_arm + 1.4, (wraps, t_arm)
    assert pwm_between(failsafe, t_arm + 0.2, t_arm + 1.5).all()


def firmware_log(run):
    log = scenarios.firmware_log(run)
    assert log is not None, "the firmware writes --log"
    return log


@pytest.fixture(scope="module")
def tilted(host_fw, tmp_path_factory):
    events = [stdin(ARM, b"a"), Event(ARM + 1.5, "nav-fault", "tilt90", after="init")]
    return fly(
        host_fw,
        CFG,
        tmp_path_factory.mktemp("tilt90"),
        duration=ARM + 3.0,
        events=events,
        bench=Bench(height=1.0),
    )


def test_failsafe_on_a_tilt_of_90_degrees(tilted):
    """Raw frames of a nose straight up: once the firmware's own estimate reaches 90 degrees
    (or stops being finite), every PWM is 0 within 10 ticks, and stays 0."""
    log = firmware_log(tilted)
    armed = log["armed"] > 0
    tilt = np.maximum(np.abs(log["phi"]), np.abs(log["theta"]))
    bad = armed & (~np.isfinite(tilt) | (tilt >= np.pi / 2))
    assert bad.any(), "the raw data drove the estimate to 90 degrees"
    k = int(np.flatnonzero(bad)[0])
    pwm = np.stack([log[f"pwm{i}"] for i in range(1, 5)], axis=1)
    assert not pwm[k + FAULT_TICKS :].any()
    # the firmware's log says what the speed packets say
    _, sent = tilted.pwm()
    assert np.array_equal(sent[-len(pwm) :][-50:], pwm[-50:])


# Wrong sensor readings while hovering at 1 m (a reviewer's reproductions): the sonar reads
# 0.3 m for 1 s; the sonar's raw range is 0 with the new-echo bit (-0.41 m) from then on; the
# accelerometer's z is at full scale (4095) for 0.1 s. README "Altitude failsafe": the firmware
# holds the altitude or lands, and never climbs beyond the sonar's range.
def _sonar_03(w):
    if w[facts.W_SONAR] & facts.SONAR_NEW_ECHO:
        w[facts.W_SONAR] = facts.SONAR_NEW_ECHO | (facts.SONAR_OFFSET + 638)
    return w


def _sonar_0(w):
    if w[facts.W_SONAR] & facts.SONAR_NEW_ECHO:
        w[facts.W_SONAR] = facts.SONAR_NEW_ECHO
    return w


def _acc_z_full(w):
    w[facts.W_ACC + 2] = 4095
    return w


WRONG_READINGS = {
    "sonar 0.3 m for 1 s": (_sonar_03, 200),
    "sonar raw 0": (_sonar_0, None),
    "accelerometer z full scale 0.1 s": (_acc_z_full, 20),
}
WRONG_AT = ARM + 4.0  # hovering at 1 m by then
HOLD_BOUND_M = 0.3  # held: within 0.3 m of 1 m


def _corrupt(mod, frames):
    import struct

    from asmcgen.vdrone.navboard import NavBoard, checksum

    def install(drone):
        nav, left = drone.nav, [frames]

        def frame(plant):
            out = NavBoard.frame(nav, plant)
            if left[0] is not None:
                if left[0] <= 0:
                    return out
                left[0] -= 1
            w = mod(list(struct.unpack("<30H", out)))
            w[facts.W_CHECKSUM] = checksum(w)
            return struct.pack("<30H", *w)

        nav.frame = frame

    return install


@pytest.fixture(scope="module", params=list(WRONG_READINGS))
def wrong_reading(request, host_fw, tmp_path_factory):
    mod, frames = WRONG_READINGS[request.param]
    events = [stdin(ARM, b"a"), Event(WRONG_AT, "call", _corrupt(mod, frames), after="init")]
    return fly(
        host_fw, CFG, tmp_path_factory.mktemp("wrong"), duration=WRONG_AT + 8.0, events=events
    )


def test_a_wrong_altitude_reading_holds_or_lands(wrong_reading):
    run = wrong_reading
    s = run.samples
    after = s["t"] > run.init_end + WRONG_AT
    assert abs(s["z"][after][0] - 1.0) < 0.05, "hovering at 1 m when the reading goes wrong"
    assert s["z"][after].max() < 1.0 + HOLD_BOUND_M  # never climbs away
    _, pwm = run.pwm()
    held = abs(s["z"][-1] - 1.0) < HOLD_BOUND_M and pwm[-1].all()
    landed = s["z"][-1] < 0.05 and not pwm[-1].any() and "landed, disarmed" in run.stderr
    assert held or landed, (s["z"][-1], pwm[-1])
    assert run.errors == []


def test_a_navboard_that_never_pauses_with_nonblock_stripped(host_fw, tmp_path):
    """Item 3: the port ignores O_NONBLOCK (the interposer strips it) and the stream never
    pauses; the loop keeps its 200 Hz and the failsafe still runs."""
    events = [
        stdin(ARM, b"a"),
        Event(ARM + 1.0, "nav-fault", "flood", after="init"),
        Event(ARM + 2.5, "block-motor", 1, after="init"),
    ]
    run = fly(
        host_fw,
        CFG,
        tmp_path,
        duration=ARM + 3.0,
        events=events,
        bench=Bench(),
        strip_nonblock=True,
    )
    assert not any("hung" in e for e in run.errors), run.errors
    assert run.nav_overruns > 0  # the port's buffer stayed full
    t, pwm = run.pwm()
    t_flood = ARM + 1.0 + run.init_end
    t_cut = next(tt for tt, ev in run.applied if ev.kind == "block-motor")
    n = np.count_nonzero((t >= t_flood) & (t < t_cut))
    assert n / (t_cut - t_flood) == pytest.approx(1 / CFG.sample_time, rel=0.02)
    assert nonzero_packets_after(run, t_cut) <= FAULT_TICKS


def test_the_firmware_reads_the_sonar_as_published(hover):
    """Item 4: 880 counts read 0 m, 0.47 mm per count: the firmware's altitude on the ground
    and in the hover agrees with the plant's height."""
    log = firmware_log(hover.run)
    s = hover.run.samples
    truth = np.interp(log["t"], s["t"], s["z"])
    since_arm = log["t"] - hover.arm_time
    on_ground = (since_arm > -0.5) & (since_arm < 0)
    hold = (since_arm > 5.0) & (since_arm < 10.0)
    assert on_ground.sum() > 50 and hold.sum() > 900
    assert np.all(np.abs(log["z"][on_ground]) < 0.02)
    assert np.max(np.abs(log["z"][hold] - truth[hold])) < 0.02


ARMING = [
    (b"a\n", "echo a"),
    (b"d", None),
    (b"x", None),
    (b"a\r\n", "printf 'a\\r\\n'"),
    (b"d\n", None),
    (b"a", "echo -n a"),
    (b" d ", None),
]


@pytest.fixture(scope="module")
def arming(host_fw, tmp_path_factory):
    second = {}

    def start_second(drone):
        """A second firmware on the same devices and lock, while the first runs."""
        log = drone.work / "firmware-log.txt"  # the running instance's --log
        second["log_before"] = log.read_bytes()
        proc = subprocess.run(
            [*host_fw.command, *drone.device_args(), "--log", str(log)],
            capture_output=True,
            text=True,
            timeout=20,
            stdin=subprocess.DEVNULL,
        )
        second["rc"], second["stderr"] = proc.returncode, proc.stderr
        second["log_after"] = log.read_bytes()

    events = [stdin(ARM + 0.6 * i, data) for i, (data, _) in enumerate(ARMING)]
    events.append(Event(ARM + 0.3, "call", start_second, after="init"))
    run = fly(
        host_fw,
        CFG,
        tmp_path_factory.mktemp("arming"),
        events=events,
        duration=ARM + 0.6 * len(ARMING),
    )
    return run, second


@pytest.mark.parametrize("i", range(len(ARMING)))
def test_arming_bytes(arming, i):
    """Item 8: `a` arms, `d` disarms; newline, carriage return, space ignored; other bytes
    ignored and logged. `echo a`, `printf 'a\\r\\n'` and `echo -n a` all arm."""
    run, _ = arming
    data, _ = ARMING[i]
    t0 = next(t for t, ev in run.applied if ev.kind == "stdin" and ev.value == data)
    armed_before = pwm_between(run, t0 - 0.1, t0 - 0.01).any()
    after = pwm_between(run, t0 + 0.3, t0 + 0.55)
    if b"a" in data:
        assert after.any(axis=1).all()  # armed: the motors run (each packet)
    elif b"d" in data:
        assert not after.any()
    else:  # "x": nothing changes, and it is logged
        assert after.any() == armed_before
        assert "0x78" in run.stderr or "'x'" in run.stderr


@pytest.fixture(scope="module")
def operator_words(host_fw, tmp_path_factory):
    """`echo disarm` on the ground, an arm, `aaaaaaaad` in flight, then 10000 garbage tokens."""
    events = [
        stdin(ARM, b"disarm\n"),
        stdin(ARM + 1.0, b"a\n"),
        stdin(ARM + 4.0, b"aaaaaaaad"),
        stdin(ARM + 4.5, b"x\n" * 10000),
    ]
    return fly(host_fw, CFG, tmp_path_factory.mktemp("words"), duration=ARM + 7.0, events=events)


def test_disarm_never_arms_and_a_d_is_never_dropped(operator_words):
    run = operator_words
    t = {ev.value[:9]: tt for tt, ev in run.applied if ev.kind == "stdin"}
    assert not pwm_between(run, t[b"disarm\n"], t[b"a\n"]).any(), "`echo disarm` armed"
    assert pwm_between(run, t[b"aaaaaaaad"] - 0.5, t[b"aaaaaaaad"] - 0.01).all(), "flying"
    assert nonzero_packets_after(run, t[b"aaaaaaaad"]) <= FAULT_TICKS
    assert not pwm_between(run, t[b"aaaaaaaad"] + 0.1, t[b"aaaaaaaad"] + 3.0).any()


def test_garbage_on_the_operator_channel_is_reported_once_a_second(operator_words):
    run = operator_words
    lines = [ln for ln in run.stderr.splitlines() if "ignored" in ln]
    # 10000 tokens, 64 bytes a tick: over 1.6 s, at most one report a second (and the first)
    assert 1 <= len(lines) <= 4, lines
    assert "0x78" in run.stderr


def test_a_second_instance_refuses(arming):
    """Item 10: a second start while the first runs exits 2 with one line, touching nothing."""
    run, second = arming
    assert second["rc"] == 2
    assert len(second["stderr"].strip().splitlines()) == 1
    # the running instance's --log is not truncated by the refused one (lock before the log)
    before, after = second["log_before"], second["log_after"]
    assert before.startswith(b"tick,") and after.startswith(before)
    assert run.errors == []


def test_the_arm_build_flies_under_qemu(tmp_path):
    """The ARM build's objects, linked a second time with the GPIO shim (a test link), under
    qemu-arm -r 2.6.32.9 on the same pseudo-terminals."""
    build = vdrone_firmware.build("asmc", "ardrone2", tmp_path / "fw")
    fl = prepare(build, tmp_path / "fly", relink=vdrone_firmware.relink)
    assert fl.command[:3] == ("qemu-arm", "-r", "2.6.32.9")
    run = fly(
        fl, CFG, tmp_path / "run", duration=ARM + 1.5, events=[stdin(ARM, b"a")], bench=Bench()
    )
    assert run.errors == [], run.errors[:5]
    assert run.motor.started
    assert pwm_between(run, run.init_end + ARM + 0.5, run.init_end + ARM + 1.4).all()


def test_real_time_smoke(host_fw, tmp_path):
    """One short run on the real clock: the 2 s cut-out reset, the init, and speed packets
    flowing. The rate is not a bound here: on a shared machine the emulator's Python answering
    each tick's GPIO read in real time is what limits it (the rate is checked on the virtual
    clock); at least half of it shows the loop runs."""
    run = fly(host_fw, CFG, tmp_path, duration=3.5, realtime=True, after_init=False)
    assert run.motor.started and run.errors == []
    t, _ = run.pwm()
    late = t[t > t[-1] - 1.0]
    assert 0.5 / CFG.sample_time <= len(late) / 1.0 <= 1.02 / CFG.sample_time


def test_cli_vdrone_refuses_a_bad_output_path(tmp_path):
    f = tmp_path / "a-file"
    f.write_text("")
    proc = subprocess.run(
        [sys.executable, "-m", "asmcgen", "vdrone", "-o", str(f)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "a-file" in proc.stderr


def _vdrone_cli(*args, cwd=ROOT):
    return subprocess.run(
        [sys.executable, "-m", "asmcgen", "vdrone", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=60,
        env={**__import__("os").environ, "PYTHONPATH": str(ROOT)},
    )


@pytest.mark.parametrize("name", [".", "..", "", "sub/.."])
def test_cli_vdrone_refuses_dot_dotdot_and_empty_before_flying(tmp_path, name):
    (tmp_path / "sub").mkdir()
    (tmp_path / "keep.txt").write_text("user data")
    proc = _vdrone_cli("-o", name, cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "flew" not in proc.stdout
    assert (tmp_path / "keep.txt").read_text() == "user data"


def test_cli_vdrone_refuses_a_folder_that_is_not_its_output(tmp_path):
    """A non-empty folder without the marker of an earlier output is left alone (exit 2)."""
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("user data")
    proc = _vdrone_cli("-o", str(out))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "thesis.tex" in proc.stderr and "asmcgen did not write" in proc.stderr
    assert (out / "thesis.tex").read_text() == "user data"


def test_a_flight_cut_short_is_one_line_naming_the_exit_status(tmp_path):
    """The firmware exits early: report.run raises FlightFailed (the CLI prints it, exit 1)
    with the firmware's exit status, and writes nothing."""
    import types

    from asmcgen.vdrone import report
    from asmcgen.vdrone.fly import Flyable

    script = tmp_path / "dies"
    script.write_text("#!/bin/sh\necho 'asmc-firmware: no devices' >&2\nexit 3\n")
    script.chmod(0o755)
    out = tmp_path / "out"
    orig = report.prepare
    try:
        report.prepare = lambda build, work, relink=None: Flyable(
            "host", (str(script),), script, script, None, False
        )
        with pytest.raises(report.FlightFailed, match="status 3: asmc-firmware: no devices"):
            report.run(CFG, "host", "hover", out, build=lambda c, t, d: types.SimpleNamespace())
    finally:
        report.prepare = orig
    assert not out.exists()


def test_cli_vdrone_motor_test(tmp_path):
    out = tmp_path / "mt"
    proc = _vdrone_cli("--scenario", "motor-test", "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    table = (out / "metrics.md").read_text().splitlines()
    assert [row.split("|")[1].strip() for row in table[2:]] == [
        f"board motor {m}" for m in (1, 2, 3, 4)
    ]
    assert [float(row.split("|")[2]) for row in table[2:]] == [1, 2, 3, 4]
    assert (out / OUTPUT_MARKER).is_file() and (out / "motor-test.csv").is_file()
    # a second run replaces its own earlier output
    assert _vdrone_cli("--scenario", "motor-test", "-o", str(out)).returncode == 0
    # ... but not a file added to it since: refused before flying, the file kept
    (out / "mine.txt").write_text("user data")
    proc = _vdrone_cli("--scenario", "motor-test", "-o", str(out))
    assert proc.returncode == 2 and "'mine.txt'" in proc.stderr and "flew" not in proc.stdout
    assert (out / "mine.txt").read_text() == "user data"


def test_cli_vdrone_hover(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "asmcgen", "vdrone", "--scenario", "hover", "-o", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "flew" in proc.stdout and "sha256" in proc.stdout
    rows = (out / "hover.csv").read_text().splitlines()
    assert rows[0].startswith("t_since_arm,t,x,y,z,roll,pitch,yaw")
    assert (out / "hover.png").stat().st_size > 10_000
    table = (out / "metrics.md").read_text()
    z_err = float(table.splitlines()[2].split("|")[2])
    assert z_err < scenarios.HOVER_BOUND_M

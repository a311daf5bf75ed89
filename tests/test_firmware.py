"""The firmware's protocol code, mixer, failsafe, estimator and loop, compiled with gcc for the
host and driven from here: against hand-computed bit patterns, frames built independently in
Python, and physical invariants."""

import math
import re
import struct
import subprocess

import cffi
import numpy as np
import pytest

from asmcgen import firmware, laws
from asmcgen.config import shipped_config_path
from firmware_cdef import proto_cdef

from conftest import run_cli

STALE, NONFINITE, ARMED, SATURATED = 1 << 17, 1 << 18, 1 << 16, 1 << 20


@pytest.fixture(scope="module")
def fw(tmp_path_factory):
    build = tmp_path_factory.mktemp("proto")
    subprocess.run(
        ["make", "-s", "-C", str(firmware.firmware_dir()), "proto", f"BUILD={build}"],
        check=True,
        capture_output=True,
    )
    ffi = cffi.FFI()
    ffi.cdef(proto_cdef())
    return ffi, ffi.dlopen(str(build / "libfwproto.so"))


# --- motor board -------------------------------------------------------------------------------


def _packet(fw, pwm):
    ffi, lib = fw
    out = ffi.new("uint8_t[5]")
    lib.mb_speed_packet(ffi.new("uint16_t[4]", pwm), out)
    return bytes(out)


def test_motor_packets_match_hand_computed_bit_patterns(fw):
    assert _packet(fw, [0, 0, 0, 0]) == bytes([0b00100000, 0, 0, 0, 0])
    # 001 111111111 000000000 000000000 000000000 0
    assert _packet(fw, [511, 0, 0, 0]) == bytes([0b00111111, 0b11110000, 0, 0, 0])
    # motor 4 = 1 sits just above the trailing zero bit
    assert _packet(fw, [0, 0, 0, 1]) == bytes([0b00100000, 0, 0, 0, 0b00000010])
    # 001 000000001 000000010 000000011 000000100 0
    assert _packet(fw, [1, 2, 3, 4]) == bytes(
        [0b00100000, 0b00010000, 0b00010000, 0b00001100, 0b00001000]
    )
    for pwm in ([300, 17, 511, 256], [128, 64, 32, 16]):
        bits = "001" + "".join(format(v, "09b") for v in pwm) + "0"
        assert _packet(fw, pwm) == int(bits, 2).to_bytes(5, "big")
    assert _packet(fw, [600, 0, 0, 1000]) == _packet(fw, [511, 0, 0, 511])  # clamped
    # the first values past 9 bits saturate at 511 and spill into no neighbour
    top = bytes([0b00111111, 0b11111111, 0b11111111, 0b11111111, 0b11111110])
    assert _packet(fw, [512, 512, 512, 512]) == _packet(fw, [65535, 1023, 513, 512]) == top


def test_motor_packets_parse_back_and_bad_headers_are_refused(fw):
    ffi, lib = fw
    pwm = ffi.new("uint16_t[4]")
    rng = np.random.default_rng(0)
    for _ in range(200):
        v = [int(x) for x in rng.integers(0, 512, 4)]
        assert lib.mb_parse_speed_packet(_packet(fw, v), pwm) == 0 and list(pwm) == v
    assert lib.mb_parse_speed_packet(bytes([0b01000000, 0, 0, 0, 0]), pwm) == -1
    assert lib.mb_parse_speed_packet(bytes([0b00100000, 0, 0, 0, 1]), pwm) == -1


# --- navigation board --------------------------------------------------------------------------


def _swap16(v):
    return ((v & 0xFF) << 8) | (v >> 8)


def nav_words(
    seq,
    acc=(2048, 2048, 2560),
    gyro=(0, 0, 0),
    ultrasound=0x8000 | 3008,
    pressure=0x0001ABCD,
    temp_pressure=0x1234,
    mag=(10, -20, 30),
    gradient=-7,
    checksum_delta=0,
):
    """The 30 words of a navdata frame, laid out from the table in ardrone2.md."""
    v = (pressure & 0xFFFF0000) | _swap16(pressure & 0xFFFF)  # bytes 0 and 1 swapped on the wire
    words = [0x3A, seq, *acc, *(g & 0xFFFF for g in gyro), 300, 310, ultrasound]  # words 0-10
    words += [1101, 1102, 1103, 1104, 1105, 1106, 1107, 1108]  # 11-18
    words += [0x5678, 0x0009]  # 19-20
    words += [gradient & 0xFFFF, 1]  # 21, 22
    words += [v & 0xFFFF, v >> 16, _swap16(temp_pressure)]  # 23-25
    words += [mag[1] & 0xFFFF, mag[0] & 0xFFFF, mag[2] & 0xFFFF]  # 26-28: y x z
    assert len(words) == 29
    words.append((sum(words[1:29]) + checksum_delta) & 0xFFFF)  # 29
    return words


def nav_bytes(seq, **kw):
    return struct.pack("<30H", *nav_words(seq, **kw))


def _feed(fw, data, parser=None, chunk=None):
    ffi, lib = fw
    p = parser or ffi.new("nav_parser *")
    if parser is None:
        lib.nav_parser_init(p)
    frames, used, f = [], ffi.new("size_t *"), ffi.new("nav_frame *")
    pieces = [data] if chunk is None else [data[i : i + chunk] for i in range(0, len(data), chunk)]
    for piece in pieces:
        off = 0
        while off < len(piece):
            got = lib.nav_parser_feed(p, piece[off:], len(piece) - off, used, f)
            off += used[0]
            if got:
                frames.append(
                    (f.seq, tuple(f.acc), tuple(f.gyro), f.ultrasound, f.pressure, tuple(f.mag))
                )
    return frames, p


def test_a_valid_frame_is_decoded(fw):
    frames, p = _feed(fw, nav_bytes(7, gyro=(-5, 12, -300)))
    assert frames == [
        (7, (2048, 2048, 2560), (-5, 12, -300), 0x8000 | 3008, 0x0001ABCD, (10, -20, 30))
    ]
    assert p.frames == 1 and p.bad_checksums == 0 and p.skipped_bytes == 0


def test_every_word_from_21_on_decodes_where_the_table_puts_it(fw):
    """Gradient at 21, echo init 22, pressure 23-24 with bytes 0/1 swapped, its temperature
    at 25 swapped, magnetometer y, x, z at 26-28 (ardrone2.md)."""
    ffi, lib = fw
    data = nav_bytes(
        9, pressure=0x00029F3C, temp_pressure=0x6A11, mag=(-300, 411, -52), gradient=-1234
    )
    assert data[46:48] == bytes([0x9F, 0x3C])  # the BMP180's reading, MSB first
    f = ffi.new("nav_frame *")
    p = ffi.new("nav_parser *")
    lib.nav_parser_init(p)
    used = ffi.new("size_t *")
    assert lib.nav_parser_feed(p, data, len(data), used, f) == 1
    assert f.gradient == -1234 and f.echo_init == 1
    assert list(f.echo) == [1101, 1102, 1103, 1104, 1105, 1106, 1107, 1108]
    assert f.sum_echo == 0x00095678
    assert f.pressure == 0x00029F3C and f.temp_pressure == 0x6A11
    assert struct.unpack_from("<3h", data, 52) == (411, -300, -52)  # words 26-28: y, x, z
    assert tuple(f.mag) == (-300, 411, -52)  # x, y, z


def test_the_checksum_is_the_sum_of_words_1_to_28(fw):
    words = nav_words(3)
    words[29] = sum(words[1:29]) % 65536
    frames, _ = _feed(fw, struct.pack("<30H", *words))
    assert len(frames) == 1
    words[28] ^= 1  # word 28 is inside the sum
    frames, p = _feed(fw, struct.pack("<30H", *words))
    assert frames == [] and p.bad_checksums == 1


def test_sonar_uses_the_published_conversion_below_2_2_m(fw):
    _, lib = fw
    for raw, metres in ((880, 0.0), (880 + 1000, 0.47), (880 + 2128, 1.00016)):
        assert lib.nav_sonar_height(0x8000 | raw) == pytest.approx(metres, abs=1e-5)
    assert lib.nav_sonar_usable(0x8000 | (880 + 4000))  # 1.88 m
    assert not lib.nav_sonar_usable(0x8000 | (880 + 5000))  # 2.35 m: out of its range
    assert not lib.nav_sonar_usable(880 + 1000)  # bit 15 clear: no new echo


def test_a_repeated_sequence_number_is_dropped_and_the_wrap_is_not(fw):
    ffi, lib = fw
    s = ffi.new("nav_seq *")
    lib.nav_seq_init(s)
    got = [lib.nav_seq_advance(s, q) for q in (65533, 65534, 65534, 65535, 0, 1, 1, 1, 3)]
    assert got == [1, 1, 0, 1, 1, 1, 0, 0, 2] and s.repeats == 3


@pytest.mark.parametrize("text", [b"a\n", b"a", b"a\r\n", b" a \n"])
def test_every_usual_way_of_sending_a_arms(fw, text):
    """`echo a`, `echo -n a` (ended by the next tick bringing nothing), `printf 'a\\r\\n'`."""
    ffi, lib = fw
    ops, p = ffi.new("op_commands *"), ffi.new("op_parser *")
    lib.op_clear(ops)
    lib.op_parser_init(p)
    lib.op_parse(p, text, len(text), ops)
    lib.op_end_of_input(p, ops)
    assert ops.count == 1 and ops.commands[0] == b"a" and ops.ignored == 0


def test_other_tokens_are_ignored_and_counted(fw):
    ffi, lib = fw
    ops, p = ffi.new("op_commands *"), ffi.new("op_parser *")
    lib.op_clear(ops)
    lib.op_parser_init(p)
    lib.op_parse(p, b"x d \tl\n", 7, ops)  # "x", then a d, then the token "\tl"
    assert b"".join(ops.commands[0 : ops.count]) == b"d" and ops.ignored == 2
    assert ops.first_ignored == ord("x")


def test_a_bad_checksum_is_refused(fw):
    frames, p = _feed(fw, nav_bytes(1, checksum_delta=1))
    assert frames == [] and p.bad_checksums == 1


def test_a_truncated_frame_does_not_hide_the_next(fw):
    data = nav_bytes(1)[:37] + nav_bytes(2) + nav_bytes(3)
    frames, p = _feed(fw, data)
    assert [f[0] for f in frames] == [2, 3] and p.bad_checksums >= 1


@pytest.mark.parametrize("chunk", [None, 1, 7])
def test_frames_inside_garbage_are_found(fw, chunk):
    rng = np.random.default_rng(5)
    garbage = [bytes(rng.integers(0, 256, n, dtype=np.uint8)) for n in (13, 101, 3)]
    garbage[1] = garbage[1][:50] + b"\x3a\x00" + garbage[1][50:]  # a false frame start
    data = garbage[0] + nav_bytes(10) + garbage[1] + nav_bytes(11) + garbage[2] + nav_bytes(12)
    frames, p = _feed(fw, data, chunk=chunk)
    assert [f[0] for f in frames] == [10, 11, 12]
    assert p.skipped_bytes > 0


# --- mixer -------------------------------------------------------------------------------------


def _params(fw, k2=7.659e-6, k1=0.0):
    ffi, lib = fw
    p = ffi.new("mixer_params *", {"k2": k2, "k1": k1, "pwm_min": 0, "pwm_max": 511})
    p.f_min, p.f_max = lib.mixer_thrust(p, 0), lib.mixer_thrust(p, 511)
    return p


def _mix(fw, p, U):
    ffi, lib = fw
    F, back = ffi.new("float[4]"), ffi.new("float[4]")
    flags = lib.mixer_forces(p, ffi.new("float[4]", list(U)), F)
    lib.mixer_unmix(F, back)
    return flags, np.array(list(F)), np.array(list(back))


def test_mix_then_unmix_is_the_identity(fw):
    p = _params(fw)
    rng = np.random.default_rng(1)
    for _ in range(500):
        U = np.r_[rng.uniform(1.0, 7.0), rng.uniform(-0.3, 0.3, 3)]
        flags, F, back = _mix(fw, p, U)
        assert flags == 0 and np.all(F >= p.f_min) and np.all(F <= p.f_max)
        np.testing.assert_allclose(back, U, atol=2e-6)


def test_saturation_keeps_the_attitude_commands(fw):
    p = _params(fw)
    for U in ([50.0, 0.4, -0.2, 0.3], [0.05, 0.3, 0.1, -0.2], [7.99, 0.01, 0.02, 0.03]):
        flags, F, back = _mix(fw, p, U)
        assert flags == 1  # only the collective moved
        assert np.all(F >= p.f_min - 1e-6) and np.all(F <= p.f_max + 1e-6)
        np.testing.assert_allclose(back[1:], U[1:], atol=2e-6)  # U2..U4 kept exactly
        assert abs(back[0] - U[0]) > 1e-3
    flags, F, back = _mix(fw, p, [4.0, 5.0, 0.0, 0.0])  # more than the motors can do
    assert flags == 3 and np.all(F >= p.f_min - 1e-6) and np.all(F <= p.f_max + 1e-6)
    assert back[1] > 0 and abs(back[2]) < 1e-6 and abs(back[3]) < 1e-6  # direction kept


def test_pwm_inverts_the_thrust_curve(fw):
    ffi, lib = fw
    for k1 in (0.0, 1e-3):
        p = _params(fw, k1=k1)
        for pwm in (0, 1, 100, 367, 510, 511):
            assert lib.mixer_pwm(p, lib.mixer_thrust(p, pwm)) == pwm
        assert lib.mixer_pwm(p, -1.0) == 0 and lib.mixer_pwm(p, 1e9) == 511
        assert lib.mixer_pwm(p, math.nan) == 0


# --- failsafe and estimator --------------------------------------------------------------------


def test_failsafe_arms_only_on_request_and_latches_faults(fw):
    ffi, lib = fw
    s = ffi.new("failsafe *")
    lib.failsafe_init(s)
    assert lib.failsafe_check(s, 0) == 0  # never armed: motors off
    assert lib.failsafe_request(s, 1) == 1 and lib.failsafe_check(s, 0) == 1
    assert lib.failsafe_request(s, 1) == 0  # still armed, no re-initialization
    assert lib.failsafe_check(s, STALE) == 0
    assert lib.failsafe_check(s, 0) == 0  # latched
    lib.failsafe_request(s, 0)
    assert lib.failsafe_request(s, 1) == 1 and lib.failsafe_check(s, 0) == 1  # re-armed: cleared


def test_estimator_finds_the_tilt_that_the_accelerometer_sees(fw):
    ffi, lib = fw
    e, f = ffi.new("estimator *"), ffi.new("nav_frame *")
    lib.estimator_init(e)
    f.acc = [2048, 2048, 2048 + 512]  # level: +1 g on z
    f.gyro = [3, -2, 1]  # a bias, removed by the calibration
    f.ultrasound = 0x8000 | (880 + 2128)  # 1 m: ((raw & 0x7FFF) - 880) * 0.47 mm
    while lib.estimator_update(e, f, 0.005) == 0:
        pass
    for _ in range(400):
        lib.estimator_update(e, f, 0.005)
    assert abs(e.phi) < 1e-5 and abs(e.theta) < 1e-5 and abs(e.dpsi) < 1e-5
    assert e.z == pytest.approx(1.0, abs=0.01)
    roll = 0.2  # now rolled by 0.2 rad, at rest
    f.acc = [2048, 2048 + round(512 * math.sin(roll)), 2048 + round(512 * math.cos(roll))]
    for _ in range(2000):
        lib.estimator_update(e, f, 0.005)
    assert e.phi == pytest.approx(
        math.atan2(round(512 * math.sin(roll)), round(512 * math.cos(roll))), abs=1e-4
    )


# --- the host build of the whole firmware ------------------------------------------------------


@pytest.fixture(scope="module")
def host_firmware(tmp_path_factory):
    cfg = laws.load_config(shipped_config_path("ardrone2"))
    return firmware.build(cfg, "host", tmp_path_factory.mktemp("fw-host"))


SHIM_CLOCK = r"""
#include <time.h>
/* a virtual clock: each reading 1 ms after the one before; a sleep jumps to its deadline */
static long long ns = 0;
int __wrap_clock_gettime(clockid_t c, struct timespec *t)
{
    (void)c;
    ns += 1000000;
    t->tv_sec = (time_t)(ns / 1000000000);
    t->tv_nsec = (long)(ns % 1000000000);
    return 0;
}
int __wrap_clock_nanosleep(clockid_t c, int f, const struct timespec *r, struct timespec *m)
{
    long long d = (long long)r->tv_sec * 1000000000 + r->tv_nsec;
    (void)c; (void)f; (void)m;
    if (d > ns) ns = d;
    return 0;
}
"""


def _loop_test(cmd, *args):
    out = subprocess.run(
        [*cmd, "--loop-test", *args], capture_output=True, text=True, check=True, timeout=30
    ).stdout.split()
    return float(out[out.index("elapsed") + 1]), int(out[out.index("overruns") + 1])


def test_loop_keeps_its_period_and_counts_overruns(host_firmware, tmp_path):
    """On a virtual clock (the same objects relinked to a shim), exactly: 100 ticks of 5 ms take
    0.5 s with no overrun; 7 ms of work a tick overruns every tick. And one short run in real
    time, as a smoke test: absolute deadlines never finish early."""
    (tmp_path / "clock.c").write_text(SHIM_CLOCK)
    subprocess.run(
        ["gcc", "-c", str(tmp_path / "clock.c"), "-o", str(tmp_path / "clock.o")], check=True
    )
    virtual = firmware.relink_wrapped(
        host_firmware,
        [tmp_path / "clock.o"],
        tmp_path / "fw",
        wrapped=("clock_gettime", "clock_nanosleep"),
    )
    elapsed, overruns = _loop_test([str(virtual)], "100")
    assert overruns == 0 and elapsed == pytest.approx(0.5, abs=0.003)  # + a few 1 ms readings
    assert _loop_test([str(virtual)], "20", "--work-us", "7000")[1] == 20
    elapsed, overruns = _loop_test(host_firmware.command(), "100")
    assert 0.5 - 0.005 <= elapsed < 1.0 and overruns <= 100


def _sim_session(build, frames):
    """Feed (y, ref, arm) frames to the firmware's sim HAL; returns (status, U, pwm) per tick."""
    data = b"".join(
        struct.pack("<4sIII8d12d", b"ASMI", k, int(arm), 0, *y, *ref)
        for k, (y, ref, arm) in enumerate(frames)
    )
    proc = subprocess.run(
        build.command("--hal", "sim"), input=data, capture_output=True, check=True
    )
    out = []
    for k in range(len(frames)):
        magic, tick, status, _, *rest = struct.unpack_from("<4sIII4d4H", proc.stdout, 56 * k)
        assert magic == b"ASMO" and tick == k
        out.append((status, np.array(rest[:4]), np.array(rest[4:])))
    assert len(proc.stdout) == 56 * len(frames)
    return out


def test_motors_turn_only_when_armed_and_stop_on_a_non_finite_sample(host_firmware):
    hover = np.zeros(8)
    ref = np.r_[1.0, np.zeros(11)]
    bad = hover.copy()
    bad[5] = math.nan
    frames = (
        [(hover, ref, False)] * 3
        + [(hover, ref, True)] * 3
        + [(bad, ref, True)]
        + [(hover, ref, True)] * 3
        + [(hover, ref, False), (hover, ref, True)]
    )
    out = _sim_session(host_firmware, frames)
    for status, u, pwm in out[:3]:  # disarmed: nothing runs
        assert status & ARMED == 0 and not u.any() and not pwm.any()
    for status, u, pwm in out[3:6]:  # armed: the controller commands
        assert status & ARMED and u[0] > 0 and pwm.min() > 0
    for status, _u, pwm in out[6:10]:  # NaN: stopped, latched
        assert status & NONFINITE and not pwm.any()
    status, u, pwm = out[10]  # disarmed after a flight: nothing left of it
    assert status & ARMED == 0 and not u.any() and not pwm.any()
    status, u, pwm = out[11]  # disarm and re-arm clears it
    assert status & NONFINITE == 0 and pwm.min() > 0


# --- the drone HAL on the fake platform: boards written from ardrone2.md -----------------------
# libfwfake.so is the whole firmware (main as fw_main) over platform_fake.c: a virtual clock and
# scripted devices. `Boards` answers as ardrone2.md says the boards do; the firmware's source is
# not consulted for what to expect.

FAKE_CDEF = """
typedef int64_t plat_ns;
typedef struct {
    int (*on_open)(const char *path);
    int (*on_write)(int fd, const uint8_t *buf, size_t n);
    int (*on_gpio)(int op, int pin, int value);
    void (*on_time)(plat_ns now);
} fake_hooks;
typedef struct {
    uint32_t unpolled_reads; uint32_t unbounded_polls; uint32_t sleeps; uint64_t consumed[8];
} fake_stats;
void fake_reset(const fake_hooks *h, plat_ns start);
void fake_push(int fd, const uint8_t *buf, size_t n);
size_t fake_queued(int fd);
void fake_set_lock_busy(int busy);
void fake_request_stop(void);
plat_ns fake_now(void);
const fake_stats *fake_get_stats(void);
int fw_main(int argc, char **argv);
"""
STDIN, MOTORS, NAV, GPIO = 0, 3, 4, 5
PATHS = {b"/fake/motors": MOTORS, b"/fake/nav": NAV, b"/fake/gpio": GPIO}
MS = 1_000_000
SELECT = (171, 172, 173, 174)  # board motors 1..4
CUTOUT_RESET, CUTOUT, NAV_RESET = 175, 176, 177
CALIBRATION = 200  # frames; README: FW_CALIBRATION_SAMPLES
LEVEL = dict(acc=(2048, 2048, 2048 + 512), ultrasound=0x8000 | 880)  # at rest on the ground


@pytest.fixture(scope="module")
def fake(tmp_path_factory):
    cfg = laws.load_config(shipped_config_path("ardrone2"))
    build = tmp_path_factory.mktemp("fake")
    from asmcgen.codegen.render import write_atomically
    from asmcgen.pipeline import generate

    _, files = generate(cfg)
    write_atomically(files, build / "ctrl")
    subprocess.run(
        [
            "make",
            "-s",
            "-C",
            str(firmware.firmware_dir()),
            "fake",
            f"BUILD={build}",
            f"CONTROLLER_DIR={build / 'ctrl'}",
            "NAME=ardrone2",
            f"FW_DEFS={' '.join(firmware.motor_defines(cfg))}",
        ],
        check=True,
        capture_output=True,
    )
    ffi = cffi.FFI()
    ffi.cdef(FAKE_CDEF)
    return ffi, ffi.dlopen(str(build / "libfwfake.so"))


class Boards:
    """The motor board, the navboard and the GPIO driver as ardrone2.md describes them."""

    def __init__(
        self,
        fake,
        frame=lambda k: nav_bytes(k & 0xFFFF, **LEVEL),
        operator=(),
        answer_multicast=True,
        cutout_at=None,
        stop_at=None,
        flood=0,
    ):
        self.ffi, self.lib = fake
        self.frame, self.operator = frame, dict(operator)  # tick -> bytes on stdin
        self.answer_multicast, self.cutout_at, self.stop_at = answer_multicast, cutout_at, stop_at
        self.flood = flood  # extra bytes pushed every 5 ms
        self.events = []  # (t, kind, ...) in order
        self.levels = {}
        self.tripped = False
        self.streaming, self.next_frame, self.k = False, None, 0
        self.packets = []  # (t, pwm of board motors 1..4, nav bytes consumed)
        ffi = self.ffi
        self._cb = [
            ffi.callback("int(const char *)", self.on_open),
            ffi.callback("int(int, const uint8_t *, size_t)", self.on_write),
            ffi.callback("int(int, int, int)", self.on_gpio),
            ffi.callback("void(plat_ns)", self.on_time),
        ]
        self.hooks = ffi.new("fake_hooks *", self._cb)

    def now(self):
        return self.lib.fake_now()

    def push(self, fd, data):
        self.lib.fake_push(fd, data, len(data))

    def on_open(self, path):
        return PATHS.get(self.ffi.string(path), -1)

    def selected(self):
        return [m + 1 for m, pin in enumerate(SELECT) if self.levels.get(pin, 1) == 0]

    def on_write(self, fd, buf, n):
        data = bytes(self.ffi.buffer(buf, n))
        if fd == MOTORS and n == 5:
            bits = int.from_bytes(data, "big")
            assert bits >> 37 == 1 and bits & 1 == 0, data
            pwm = [(bits >> (28 - 9 * m)) & 0x1FF for m in range(4)]
            self.packets.append((self.now(), pwm, self.lib.fake_get_stats().consumed[NAV]))
            tick = len(self.packets)
            if tick in self.operator:
                self.push(STDIN, self.operator[tick])
            if self.stop_at == tick:
                self.lib.fake_request_stop()
            return 0
        self.events.append(
            (
                self.now(),
                "motors" if fd == MOTORS else "nav",
                data,
                self.lib.fake_get_stats().consumed[NAV],
            )
        )
        for b in data:
            if fd == NAV:
                self.streaming = {0x01: True, 0x02: False}.get(b, self.streaming)
                if b == 0x01:
                    self.next_frame = self.now()
            elif fd == MOTORS:
                sel = self.selected()
                if b == 0xE0 and len(sel) == 1:
                    self.push(MOTORS, b"\xe0\x00")
                elif b in (1, 2, 3, 4) and len(sel) == 1:
                    self.push(MOTORS, bytes([b]))
                elif b == 0xA0 and len(sel) == 4 and self.answer_multicast:
                    self.push(MOTORS, b"\xa0")
        return 0

    def on_gpio(self, op, pin, value):
        """The cut-out is a flip-flop: it trips (at packet `cutout_at`, a blocked motor) and
        reads 1 until 175 is driven low and then high again."""
        self.events.append((self.now(), ("direction", "read", "write")[op], pin, value))
        if op == 2:
            if pin == CUTOUT_RESET and value == 1 and self.levels.get(pin) == 0:
                self.tripped = False
            self.levels[pin] = value
        if op == 1 and pin == CUTOUT:
            if self.cutout_at is not None and len(self.packets) == self.cutout_at:
                self.tripped = True
            return int(self.tripped)
        return 0

    def on_time(self, now):
        while self.streaming and self.next_frame <= now:
            data = self.frame(self.k)
            self.k += 1
            self.next_frame += 5 * MS
            if data:
                self.push(NAV, data)
            if self.flood:
                self.push(NAV, bytes(self.flood))

    def run(self, *args, log=None):
        self.lib.fake_reset(self.hooks, 1000 * MS)
        self.push(NAV, bytes(range(256)) * 2)  # what the navboard sent before the stop
        argv = [
            b"asmc-firmware",
            b"--motors",
            b"/fake/motors",
            b"--navboard",
            b"/fake/nav",
            b"--gpio",
            b"/fake/gpio",
            b"--lock",
            b"/fake/lock",
            *args,
        ]
        if log is not None:
            argv += [b"--log", str(log).encode()]
        keep = [self.ffi.new("char[]", a) for a in argv]
        return self.lib.fw_main(len(keep), self.ffi.new("char *[]", keep))

    def pwm(self):
        return np.array([p for _, p, _ in self.packets])


def _expected_init():
    """The motor-board init of ardrone2.md, as (pin, value) GPIO writes and bytes sent."""
    seq = [("write", CUTOUT_RESET, 0), ("write", CUTOUT_RESET, 1)]
    seq += [("write", pin, 1) for pin in SELECT]
    for m, pin in enumerate(SELECT):
        seq += [("write", pin, 0), ("motors", 0xE0), ("motors", m + 1), ("write", pin, 1)]
    seq += [("write", pin, 0) for pin in SELECT] + [("motors", 0xA0)] * 5
    return seq + [("write", CUTOUT_RESET, 0), ("write", CUTOUT_RESET, 1)]


def test_motor_init_gpio_and_navboard_start_follow_the_facts(fake):
    b = Boards(fake)
    assert b.run(b"--ticks", b"5") == 0
    init = []
    for e in b.events:
        if e[1] == "write" and 171 <= e[2] <= 175:
            init.append(("write", e[2], e[3]))
        elif e[1] == "motors":
            init += [("motors", x) for x in e[2]]
    assert init == _expected_init()
    t_low = next(e[0] for e in b.events if e[1:3] == ("write", CUTOUT_RESET))
    t_high = [e[0] for e in b.events if e[1:4] == ("write", CUTOUT_RESET, 1)][0]
    assert t_high - t_low >= 1900 * MS  # the flip-flop reset: ~2 s
    # directions: never mode 0 on an output; 1 or 2 at most once per pin (none is fine)
    dirs = [(e[2], e[3]) for e in b.events if e[1] == "direction"]
    assert all(mode in (1, 2) for _, mode in dirs) and len({p for p, _ in dirs}) == len(dirs)
    assert ("write", NAV_RESET, 0) not in [e[1:4] for e in b.events]  # a low 177 resets it
    assert b.lib.fake_queued(MOTORS) == 0  # every reply was read
    nav = [e for e in b.events if e[1] == "nav"]
    assert [e[2] for e in nav] == [b"\x02", b"\x01"]  # stop, (drain), start
    assert nav[1][3] >= 512  # the old bytes were drained
    first_motor = next(e[0] for e in b.events if e[1] == "motors")
    assert nav[0][0] <= first_motor
    reads = [e for e in b.events if e[1] == "read"]
    assert len(reads) == 5 and all(e[2] == CUTOUT for e in reads)  # 176 every tick
    assert len(b.packets) == 5 + 1 and not b.pwm().any()  # one a tick, disarmed: 0; + the stop
    st = b.lib.fake_get_stats()
    assert st.unpolled_reads == 0 and st.unbounded_polls == 0


def test_a_motor_board_that_does_not_answer_the_multicast_is_a_device_error(fake):
    b = Boards(fake, answer_multicast=False)
    assert b.run(b"--ticks", b"5") == 1 and not b.packets


def test_a_second_instance_is_refused(fake):
    b = Boards(fake)
    b.lib.fake_reset(b.hooks, 0)
    b.lib.fake_set_lock_busy(1)
    keep = [b.ffi.new("char[]", a) for a in (b"fw", b"--lock", b"/fake/lock", b"--ticks", b"3")]
    assert b.lib.fw_main(len(keep), b.ffi.new("char *[]", keep)) == 2
    assert not b.events and not b.packets


def _tilted_rate(axis, counts, start):
    """Level frames; from frame `start` on, raw gyro `axis` reads `counts`."""

    def frame(k):
        gyro = [0, 0, 0]
        if k >= start:
            gyro[axis] = counts
        return nav_bytes(k & 0xFFFF, gyro=gyro, **LEVEL)

    return frame


ARM_TICK = 10  # 'a' is queued after this many speed packets; calibration ends ~200 ticks later


# Raw axes x forward, y left, z up (ardrone2.md), right-handed: a right-wing-down roll is a
# positive rotation about x, a nose-up pitch a negative one about y (y is left), a nose-right
# yaw a negative one about z (z is up). Each must raise the board motors that oppose it
# (board: 1 front-left, 2 front-right, 3 rear-right, 4 rear-left; 1 and 3 clockwise).
@pytest.mark.parametrize(
    "axis,counts,raised,lowered",
    [
        (0, +164, (2, 3), (1, 4)),  # right wing down: raise the right side
        (1, -164, (3, 4), (1, 2)),  # nose up: raise the rear
        (2, -164, (1, 3), (2, 4)),  # nose right: speed up the clockwise pair
    ],
    ids=["roll", "pitch", "yaw"],
)
def test_signed_rates_raise_the_board_motors_that_oppose_them(fake, axis, counts, raised, lowered):
    start = CALIBRATION + 150
    b = Boards(fake, frame=_tilted_rate(axis, counts, start), operator={ARM_TICK: b"a\n"})
    assert b.run(b"--ticks", b"420") == 0
    pwm = b.pwm().astype(float)
    before = pwm[start - 10]
    after = pwm[start + 8]  # 40 ms into the 10 deg/s rate
    assert before.min() > 0  # flying
    d = after - before
    up = sum(d[m - 1] for m in raised) - sum(d[m - 1] for m in lowered)
    assert up > 0
    others = {0: [(1, 2), (1, 3)], 1: [(1, 4), (1, 3)], 2: [(1, 4), (1, 2)]}[axis]
    for pair in others:  # the response dominates the other two axes
        rest = [m for m in (1, 2, 3, 4) if m not in pair]
        assert abs(sum(d[m - 1] for m in pair) - sum(d[m - 1] for m in rest)) < 0.5 * up


def _status(log):
    rows = [line.split(",") for line in log.read_text().splitlines()[1:]]
    return np.array([int(r[2], 16) for r in rows]), np.array(
        [[int(x) for x in r[-4:]] for r in rows]
    )


FLYING = CALIBRATION + 60


@pytest.mark.parametrize(
    "fault", ["silence", "frozen", "garbage", "checksum", "cutout", "on its side"]
)
def test_faults_stop_the_motors_within_10_ticks_latched_until_d_then_a(
    fake, tmp_path, capfd, fault
):
    at = FLYING + 20  # frame index (= tick, both at 200 Hz) where the fault begins
    until = at + 40

    def frame(k):
        if not (at <= k < until) or fault == "cutout":
            return nav_bytes(k & 0xFFFF, **LEVEL)
        return {
            "silence": None,
            "frozen": nav_bytes((at - 1) & 0xFFFF, **LEVEL),
            "garbage": bytes((k * 7 + i * 13) % 256 for i in range(60)),
            "checksum": nav_bytes(k & 0xFFFF, checksum_delta=1, **LEVEL),
            # gravity along raw x (+1 g on the nose-up axis): the vehicle on its tail
            "on its side": nav_bytes(
                k & 0xFFFF, acc=(2048 + 512, 2048, 2048), ultrasound=LEVEL["ultrasound"]
            ),
        }[fault]

    b = Boards(
        fake,
        frame=frame,
        operator={ARM_TICK: b"a", until + 20: b"d", until + 25: b"a"},
        cutout_at=at if fault == "cutout" else None,
    )
    log = tmp_path / "log.csv"
    assert b.run(b"--ticks", str(until + 60).encode(), log=log) == 0
    status, pwm = _status(log)
    assert pwm[at - 1].min() > 0  # flying before the fault
    assert not pwm[at + 10 : until + 21].any()  # 0 within 10 ticks, latched
    assert status[until + 10] & ARMED  # still armed: a plain a won't do
    assert pwm[until + 40].min() > 0  # d then a: flying again
    # one line on stderr for each tick that latched a new fault, naming the faults latched
    faults = status & 0x006E0000
    new = [k for k in range(1, len(status)) if faults[k] & ~faults[k - 1] and status[k] & ARMED]
    lines = [ln for ln in capfd.readouterr().err.splitlines() if "motors stopped" in ln]
    assert new and lines == [
        f"asmc-firmware: tick {k}: fault 0x{faults[k]:08x}, motors stopped until d then a"
        for k in new
    ]
    if fault == "cutout":  # the re-arm reset the flip-flop: 175 low, then high
        rearm = [e[1:4] for e in b.events if e[0] > b.packets[until + 20][0]]
        i = rearm.index(("write", CUTOUT_RESET, 0))
        assert rearm[i + 1] == ("write", CUTOUT_RESET, 1)


class _StuckCutoutReset(Boards):
    """A GPIO driver whose write to the cut-out's reset line (175) fails once the cut-out has
    tripped."""

    def on_gpio(self, op, pin, value):
        if op == 2 and pin == CUTOUT_RESET and self.tripped:
            return -1
        return super().on_gpio(op, pin, value)


def test_a_cut_out_that_cannot_be_reset_on_re_arm_is_a_device_error(fake):
    """run.h: exit status 1 is a device error. A re-arm after the cut-out tripped must reset
    its flip-flop (175 low, then high); when that GPIO write fails the firmware stops at that
    tick with status 1, its last packet to the motors a stop, instead of flying on."""
    at = FLYING + 20
    rearm = at + 45
    b = _StuckCutoutReset(fake, operator={ARM_TICK: b"a", at + 40: b"d", rearm: b"a"}, cutout_at=at)
    assert b.run(b"--ticks", str(at + 200).encode()) == 1
    assert b.tripped and len(b.packets) < rearm + 5  # it stopped at the re-arm
    assert b.pwm()[at - 1].min() > 0 and not b.pwm()[-1].any()  # flew, then stopped


def test_the_sequence_number_wrap_is_not_a_fault(fake, tmp_path):
    b = Boards(
        fake,
        frame=lambda k: nav_bytes((65535 - FLYING - 10 + k) & 0xFFFF, **LEVEL),
        operator={ARM_TICK: b"a"},
    )
    log = tmp_path / "log.csv"
    assert b.run(b"--ticks", str(FLYING + 40).encode(), log=log) == 0
    status, pwm = _status(log)
    assert pwm[FLYING:].min() > 0 and not (status[FLYING:] & 0x006E0000).any()  # no fault bit


def test_a_navboard_that_never_pauses_cannot_hold_the_loop(fake):
    b = Boards(fake, flood=600, operator={ARM_TICK: b"a"})  # 600 extra bytes every 5 ms
    assert b.run(b"--ticks", b"300") == 0
    t = np.array([p[0] for p in b.packets])
    consumed = np.diff([p[2] for p in b.packets])
    assert len(b.packets) == 301 and np.all(np.diff(t[:300]) == 5 * MS)  # it keeps its rate
    assert consumed.max() <= 256  # bounded bytes per tick
    st = b.lib.fake_get_stats()
    assert st.unpolled_reads == 0 and st.unbounded_polls == 0


@pytest.mark.parametrize("text", [b"a\n", b"a", b"a\r\n"])
def test_echo_a_arms_and_stays_armed(fake, tmp_path, text):
    b = Boards(fake, operator={ARM_TICK: text})
    log = tmp_path / "log.csv"
    assert b.run(b"--ticks", str(FLYING).encode(), log=log) == 0
    status, pwm = _status(log)
    assert not (status[: ARM_TICK - 1] & ARMED).any() and np.all(status[ARM_TICK + 1 :] & ARMED)
    # README "Other status bits": 23 while calibrating, the first 200 frames (one a tick)
    calibrating = (status >> 23) & 1
    assert calibrating[0] == 1 and np.count_nonzero(np.diff(calibrating)) == 1  # then clear
    assert abs(np.count_nonzero(calibrating) - CALIBRATION) <= 2
    assert pwm[-1].min() > 0, [(i, hex(x)) for i, x in enumerate(status) if i < 30 or i % 20 == 0]


def test_land_disarms_on_the_ground(fake, tmp_path, capfd):
    ground = dict(acc=LEVEL["acc"], ultrasound=0x8000 | (880 + 100))  # 4.7 cm
    b = Boards(
        fake,
        frame=lambda k: nav_bytes(k & 0xFFFF, **ground),
        operator={ARM_TICK: b"a", FLYING: b"l\n"},
    )
    log = tmp_path / "log.csv"
    assert b.run(b"--ticks", str(FLYING + 80).encode(), log=log) == 0
    status, pwm = _status(log)
    assert status[FLYING - 2] & ARMED and pwm[FLYING - 2].min() > 0
    assert not status[-1] & ARMED and not pwm[-1].any()
    off = next(i for i in range(FLYING, len(status)) if not status[i] & ARMED)
    assert off == FLYING + 39  # the 40th tick below 0.10 m (README)
    assert _said(capfd) == [
        "asmc-firmware: armed",
        "asmc-firmware: landing",
        "asmc-firmware: landed, disarmed",
    ]


def _said(capfd):
    """The firmware's lines on stderr (the HAL's own left out)."""
    return [ln for ln in capfd.readouterr().err.splitlines() if ln.startswith("asmc-firmware:")]


LANDING = 1 << 24  # README "Other status bits"


def _flown_log(boards, ticks, tmp_path):
    """Run `ticks` ticks with `--log`: the log's rows, and its status column as integers."""
    log = tmp_path / "log.csv"
    assert boards.run(b"--ticks", str(ticks).encode(), log=log) == 0
    rows = _log_rows(log)
    return rows, rows[:, 2].astype(int)


def _log_rows(log):
    return np.array(
        [
            [float.fromhex(x) if x.startswith("0x") else float(x) for x in line.split(",")]
            for line in log.read_text().splitlines()[1:]
        ]
    )


def test_a_re_arm_flies_exactly_as_the_first_arm_did(fake, tmp_path, capfd):
    """README "Arm, disarm, land": a fresh arm re-initializes the controller, and `d` in any
    phase ends the flight, so that an `a` after it takes off again from where the vehicle is.
    At rest on the ground, the same samples every tick: the second take-off commands the
    motors tick for tick as the first did."""
    again = FLYING + 40
    b = Boards(fake, operator={ARM_TICK: b"a", FLYING: b"d", again: b"a"})
    log = tmp_path / "log.csv"
    assert b.run(b"--ticks", str(again + 80).encode(), log=log) == 0
    rows = _log_rows(log)
    flying = np.flatnonzero(rows[:, 11] != 0)  # U1: the controller steps
    first = flying[0]
    second = flying[flying > FLYING][0]
    assert first < FLYING < second < again + 5
    # README: the take-off starts on the tick after the arm
    assert (rows[second - 2, 1], rows[second - 1, 1]) == (0, 1)
    assert np.array_equal(rows[first : first + 60, 11:], rows[second : second + 60, 11:])
    assert rows[first + 59, 11] != rows[first, 11]  # the commands changed along the climb
    assert _said(capfd) == ["asmc-firmware: " + w for w in ("armed", "disarmed", "armed")]


def test_a_second_l_during_the_landing_keeps_landing(fake, tmp_path):
    """README: `l` before the climb has started disarms at once; once the vehicle flies, `l`
    starts the landing, and a second `l` on the way down changes nothing: armed, landing, the
    controller commanding the motors (a cut would drop the vehicle)."""
    half = dict(acc=LEVEL["acc"], ultrasound=0x8000 | (880 + 1064))  # 0.50 m: not the ground
    b = Boards(
        fake,
        frame=lambda k: nav_bytes(k & 0xFFFF, **half),
        operator={ARM_TICK: b"a", FLYING: b"l", FLYING + 20: b"l"},
    )
    rows, status = _flown_log(b, FLYING + 80, tmp_path)
    assert not status[FLYING - 5] & LANDING and status[FLYING + 10] & LANDING
    assert np.all(status[FLYING + 10 :] & ARMED) and np.all(status[FLYING + 10 :] & LANDING)
    assert np.all(rows[FLYING + 10 :, 11] != 0)  # U1: the controller steps every tick


@pytest.mark.parametrize("what", ["write", "read"])
def test_a_device_error_in_flight_stops_the_firmware_with_status_1(fake, what):
    """README: exit 1 on a failed read or write; the firmware stops at that tick."""
    b = _FailingBoards(fake, what, FLYING, operator={ARM_TICK: b"a"})
    assert b.run(b"--ticks", str(FLYING + 100).encode()) == 1
    assert FLYING <= len(b.packets) < FLYING + 5
    assert b.pwm()[FLYING - 2].min() > 0


def test_a_run_starts_disarmed_whatever_ran_before_it(fake, tmp_path):
    """README "Arm, disarm, land": only `a` arms. A run that follows one stopped while flying
    (the same process, the same stack) starts disarmed, never turns a motor, and takes off
    only after its own `a`."""
    assert Boards(fake, operator={ARM_TICK: b"a"}, stop_at=FLYING).run() == 0
    log = tmp_path / "log.csv"
    assert Boards(fake).run(b"--ticks", str(FLYING).encode(), log=log) == 0
    status, pwm = _status(log)
    assert not (status & ARMED).any() and not pwm.any()


class _StopDuringInit(Boards):
    """A stop signal while the motor board's cut-out flip-flop is held in reset (175 low)."""

    def on_gpio(self, op, pin, value):
        if op == 2 and pin == CUTOUT_RESET and value == 0 and not self.packets:
            self.lib.fake_request_stop()
        return super().on_gpio(op, pin, value)


@pytest.mark.parametrize("args", [(), (b"--motor-test",)])
def test_a_stop_during_the_start_up_exits_0_without_turning_a_motor(fake, args):
    """README: exit 0 on SIGTERM/SIGINT/...; one that comes during the motor board's init is a
    stop like any other, not a device error."""
    b = _StopDuringInit(fake, operator={ARM_TICK: b"a"})
    assert b.run(*args) == 0
    assert not b.pwm().any()


def test_no_accepted_echo_for_100_frames_in_flight_lands_instead_of_cutting(fake, tmp_path, capfd):
    """README "Altitude failsafe": 100 frames without an accepted sonar echo start the landing
    (the ramp of `l`, armed, the controller flying it), not a motor cut."""
    lost = FLYING + 20

    def frame(k):  # the echo stops coming (bit 15 clear: no new echo) at frame `lost`
        word = LEVEL["ultrasound"] & (0x7FFF if k >= lost else 0xFFFF)
        return nav_bytes(k & 0xFFFF, acc=LEVEL["acc"], ultrasound=word)

    b = Boards(fake, frame=frame, operator={ARM_TICK: b"a"})
    rows, status = _flown_log(b, lost + 130, tmp_path)
    assert not (status[: lost + 95] & LANDING).any()
    assert np.all(status[lost + 105 :] & LANDING) and np.all(status[lost + 105 :] & ARMED)
    assert np.all(rows[lost + 105 :, 11] != 0)  # U1: the controller flies the landing
    said = _said(capfd)
    at = next(k for k in range(len(status)) if status[k] & LANDING)
    assert said[0] == "asmc-firmware: armed" and len(said) == 2
    assert re.fullmatch(
        rf"asmc-firmware: tick {at}: altitude lost \(100 frames without an accepted sonar "
        rf"echo, estimate -?0\.\d\d m\): landing",
        said[1],
    ), said


def test_an_altitude_estimate_above_2_2_m_lands_at_once(fake, tmp_path):
    """README "Altitude failsafe": an estimate above the sonar's 2.2 m starts the landing,
    without waiting for 100 frames without an echo. The vehicle accelerates up at 2 g from
    the ground (raw z + 1024 counts, 512 per g), its sonar following it until 2.2 m."""
    up = FLYING + 20
    a, dt = 2 * 9.80665, 0.005

    def height(k):
        return 0.5 * a * (max(k - up, 0) * dt) ** 2

    def frame(k):
        acc = (2048, 2048, 2560 + (1024 if k >= up else 0))
        counts = 880 + round(height(k) / 0.00047)
        return nav_bytes(k & 0xFFFF, acc=acc, ultrasound=0x8000 | min(counts, 0x7FFF))

    b = Boards(fake, frame=frame, operator={ARM_TICK: b"a"})
    rows, status = _flown_log(b, up + 140, tmp_path)
    above = next(k for k in range(up, len(rows)) if rows[k, 3] > 2.2)  # the estimate, z
    assert height(above) == pytest.approx(2.2, abs=0.3)
    started = next(k for k in range(up, len(rows)) if status[k] & LANDING)
    assert above <= started <= above + 2 and status[started] & ARMED


def test_the_take_off_climbs_from_the_measured_altitude_and_heading(fake, tmp_path):
    """sequence.h: the climb ramps from the measured altitude at 0.5 m/s, level, with the
    heading measured at that moment. At rest 0.5 m up, turned by a yaw rate after the
    calibration: the first tick that flies commands what CasADi's evaluation of the law gives,
    from its initial state, for the logged measurement and the reference (z + 0.5 m/s * dt,
    level, the measured psi, climbing at 0.5 m/s)."""
    half = 0x8000 | (880 + 1064)  # 0.50 m
    turn = range(CALIBRATION + 5, CALIBRATION + 45)

    def frame(k):
        gyro = (0, 0, 400 if k in turn else 0)  # 24 deg/s about raw z for 0.2 s
        return nav_bytes(k & 0xFFFF, acc=LEVEL["acc"], gyro=gyro, ultrasound=half)

    b = Boards(fake, frame=frame, operator={FLYING: b"a"})
    log = tmp_path / "log.csv"
    assert b.run(b"--ticks", str(FLYING + 10).encode(), log=log) == 0
    rows = _log_rows(log)
    k = next(i for i in range(len(rows)) if rows[i, 11] != 0)
    y = rows[k, 3:11]
    assert y[0] == pytest.approx(0.5, abs=0.01) and abs(y[3]) > 0.05  # up, and turned
    cfg = laws.load_config(shipped_config_path("ardrone2"))
    prog = laws.build(cfg)
    ref = np.r_[y[0] + 0.5 * cfg.sample_time, 0.0, 0.0, y[3], 0.5, np.zeros(7)]
    law = prog.function()
    expected = np.array(law(y, ref, prog.initial_state(), prog.parameter_values())[0]).ravel()
    assert rows[k, 11:15] == pytest.approx(expected, rel=1e-5)


def test_a_log_that_cannot_be_opened_exits_2_with_one_line(fake, tmp_path, capfd):
    """README: exit 2 and one line when `--log` cannot be opened; no motor turns."""
    b = Boards(fake, operator={ARM_TICK: b"a"})
    assert b.run(b"--ticks", b"50", log=tmp_path / "missing" / "log.csv") == 2
    err = [ln for ln in capfd.readouterr().err.splitlines() if "--log" in ln]
    assert len(err) == 1 and "cannot open it" in err[0] and not b.pwm().any()


class _LogTakenAway(Boards):
    """The log's path turns into a directory once the firmware holds the lock (as it opens
    its devices): the log is opened, and truncated, only then."""

    def __init__(self, fake, log, **kw):
        super().__init__(fake, **kw)
        self.log = log

    def on_open(self, path):
        if self.log.is_file():
            self.log.unlink()
            self.log.mkdir()
        return super().on_open(path)


def test_a_log_that_cannot_be_opened_once_the_lock_is_held_exits_2(fake, tmp_path, capfd):
    log = tmp_path / "log.csv"
    b = _LogTakenAway(fake, log, operator={ARM_TICK: b"a"})
    assert b.run(b"--ticks", b"50", log=log) == 2
    err = [ln for ln in capfd.readouterr().err.splitlines() if "--log" in ln]
    assert len(err) == 1 and "cannot open it" in err[0] and not b.pwm().any()


def test_l_before_the_climb_disarms_at_once(fake, tmp_path, capfd):
    """README: `l` before the climb has started disarms at once (here while calibrating)."""
    b = Boards(fake, operator={ARM_TICK: b"a", ARM_TICK + 20: b"l"})
    log = tmp_path / "log.csv"
    assert b.run(b"--ticks", str(FLYING).encode(), log=log) == 0
    status, pwm = _status(log)
    assert np.all(status[ARM_TICK + 2 : ARM_TICK + 20] & ARMED)
    assert not (status[ARM_TICK + 22 :] & ARMED).any() and not pwm.any()
    assert _said(capfd) == [
        "asmc-firmware: armed",
        "asmc-firmware: disarmed (land before take-off)",
    ]


def test_no_echo_at_the_arm_does_not_take_off(fake, tmp_path, capfd):
    """README: if no echo in range came in the last 100 frames, the firmware does not take
    off: it disarms and says so."""
    silent = dict(acc=LEVEL["acc"], ultrasound=880)  # bit 15 clear: never a new echo
    b = Boards(fake, frame=lambda k: nav_bytes(k & 0xFFFF, **silent), operator={FLYING: b"a"})
    log = tmp_path / "log.csv"
    assert b.run(b"--ticks", str(FLYING + 20).encode(), log=log) == 0
    status, pwm = _status(log)
    assert not (status[FLYING + 3 :] & ARMED).any() and not pwm.any()
    said = _said(capfd)
    assert said[0] == "asmc-firmware: armed" and len(said) == 2
    assert re.fullmatch(
        r"asmc-firmware: no sonar echo accepted for \d+ frames: not taking off, disarmed", said[1]
    ), said


@pytest.mark.parametrize("axis", [0, 1], ids=["roll", "pitch"])
def test_an_attitude_estimate_past_1_rad_stops_the_motors(fake, tmp_path, axis):
    """README "Failsafe": a roll or a pitch estimate beyond 1 rad is a tilt fault, seen from
    the estimate alone: a fast rotation (8 rad/s on the gyro) while the accelerometer still
    reads level, so that it never counts a tilted frame."""
    spin = FLYING + 20
    counts = round(8.0 / math.radians(1) * 16.4)  # 16.4 LSB per deg/s

    def frame(k):
        gyro = [0, 0, 0]
        if k >= spin:
            gyro[axis] = counts
        return nav_bytes(
            k & 0xFFFF, acc=LEVEL["acc"], gyro=tuple(gyro), ultrasound=LEVEL["ultrasound"]
        )

    b = Boards(fake, frame=frame, operator={ARM_TICK: b"a"})
    rows, status = _flown_log(b, spin + 60, tmp_path)
    tilt = 1 << 22  # README "Failsafe"
    past = next(k for k in range(spin, len(rows)) if abs(rows[k, 4 + axis]) > 1.0)
    assert not (status[:past] & tilt).any()
    assert status[past + 1] & tilt and not b.pwm()[past + 11 :].any()


def test_stop_sends_zero_and_exits_0(fake):
    b = Boards(fake, operator={ARM_TICK: b"a"}, stop_at=FLYING)
    assert b.run() == 0
    assert b.pwm()[FLYING - 2].min() > 0 and not b.pwm()[-1].any()


def test_motor_test_turns_each_board_motor_in_turn(fake, capfd):
    b = Boards(fake)
    assert b.run(b"--motor-test") == 0
    assert _said(capfd) == [  # README: board motors 1-4 in turn at PWM 50, 200 ticks each
        "asmc-firmware: motor test, PROPELLERS OFF: board motors 1, 2, 3, 4 in turn at PWM 50 "
        "for 200 ticks each"
    ]
    pwm = b.pwm()
    assert len(pwm) == 801 + 1 and not pwm[-2:].any()
    t = np.array([p[0] for p in b.packets[:801]])
    assert np.all(np.diff(t) == 5 * MS)  # a packet every 5 ms: 200 ticks are 1 s
    for m in range(4):
        seg = pwm[200 * m : 200 * (m + 1)]
        assert np.all(seg[:, m] == 50) and not np.delete(seg, m, axis=1).any()


def test_a_stop_during_the_motor_test_ends_it_with_zeros_and_status_0(fake):
    """README: a stop signal ends with a zero speed packet and exit 0, in the motor test too."""
    b = Boards(fake, stop_at=300)
    assert b.run(b"--motor-test") == 0
    pwm = b.pwm()
    assert 300 <= len(pwm) < 305 and pwm[299, 1] == 50 and not pwm[-1].any()


def test_a_cut_out_during_the_motor_test_stops_it_with_status_1(fake, capfd):
    """README: a cut-out (GPIO 176, a blocked motor) ends the motor test at once, the motors
    sent zeros, exit 1 with one line, like a device error."""
    b = Boards(fake, cutout_at=300)
    assert b.run(b"--motor-test") == 1
    pwm = b.pwm()
    assert 300 <= len(pwm) < 310 and not pwm[-1].any()
    assert capfd.readouterr().err.count("cut-out") == 1


class _FailingBoards(Boards):
    """Boards whose driver fails from the motors' `fail_at`-th speed packet on: the speed
    packet's write (`what` "write") or the read of the cut-out line, GPIO 176 ("read")."""

    def __init__(self, fake, what, fail_at, **kw):
        super().__init__(fake, **kw)
        self.what, self.fail_at = what, fail_at

    def on_write(self, fd, buf, n):
        if self.what == "write" and fd == MOTORS and n == 5 and len(self.packets) >= self.fail_at:
            return -1
        return super().on_write(fd, buf, n)

    def on_gpio(self, op, pin, value):
        if self.what == "read" and op == 1 and pin == CUTOUT and len(self.packets) >= self.fail_at:
            return -1
        return super().on_gpio(op, pin, value)


@pytest.mark.parametrize("what", ["write", "read"])
def test_a_device_error_during_the_motor_test_ends_it_with_status_1(fake, what):
    """README: 1 on a device error (a failed read or write); the motor test stops at that tick
    instead of running its 4 s."""
    b = _FailingBoards(fake, what, 300)
    assert b.run(b"--motor-test") == 1
    assert 300 <= len(b.packets) < 310


# --- the host binary on real devices: flags, lock, ports ---------------------------------------


def test_bad_flags_exit_2_with_one_line(host_firmware):
    for args in (["--bogus"], ["--ticks"], ["--ticks", "x"], ["--alt", "5"], ["--hal", "pc"]):
        p = subprocess.run(host_firmware.command(*args), capture_output=True, text=True)
        assert p.returncode == 2 and len(p.stderr.splitlines()) == 1, (args, p.stderr)


def test_a_held_lock_refuses_a_second_instance(host_firmware, tmp_path):
    import fcntl

    lock = tmp_path / "lock"
    with open(lock, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        p = subprocess.run(
            host_firmware.command("--lock", str(lock), "--ticks", "1"),
            capture_output=True,
            text=True,
            stdin=subprocess.DEVNULL,
        )
    assert p.returncode == 2 and "another instance" in p.stderr
    assert len(p.stderr.splitlines()) == 1


def test_a_lock_that_cannot_be_taken_says_why(host_firmware, tmp_path):
    p = subprocess.run(
        host_firmware.command("--lock", str(tmp_path / "no" / "lock")),
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        timeout=10,
    )
    assert p.returncode == 1 and len(p.stderr.splitlines()) == 1
    assert "cannot lock" in p.stderr and "No such file or directory" in p.stderr


def test_a_motor_port_that_is_not_a_terminal_says_the_setup_failed(host_firmware, tmp_path):
    gpio = tmp_path / "gpio"
    gpio.write_bytes(b"")
    p = subprocess.run(
        host_firmware.command(
            "--motors", "/dev/null", "--gpio", str(gpio), "--lock", str(tmp_path / "l")
        ),
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        timeout=10,
    )
    assert p.returncode == 1
    assert "/dev/null opened, but setting it up as a serial port failed" in p.stderr


@pytest.mark.parametrize(
    "flag", [["--ticks", "5"], ["--alt", "1.5"], ["--log", "x.csv"], ["--no-step"]]
)
def test_the_motor_test_refuses_flags_it_would_ignore(host_firmware, tmp_path, flag):
    p = subprocess.run(
        host_firmware.command("--motor-test", *flag),
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        timeout=10,
        cwd=tmp_path,
    )
    assert p.returncode == 2 and len(p.stderr.splitlines()) == 1 and flag[0] in p.stderr
    assert not (tmp_path / "x.csv").exists()


def test_ports_are_raw_with_clocal_and_cread(host_firmware, tmp_path):
    import os
    import termios

    ports = [os.openpty() for _ in range(2)]
    names = [os.ttyname(s) for _, s in ports]
    gpio = tmp_path / "gpio"  # a regular file: its first ioctl fails
    gpio.write_bytes(b"")
    p = subprocess.run(
        host_firmware.command(
            "--motors",
            names[0],
            "--navboard",
            names[1],
            "--gpio",
            str(gpio),
            "--lock",
            str(tmp_path / "l"),
        ),
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        timeout=10,
    )
    assert p.returncode == 1  # a device error
    for (_, slave), speed in zip(ports, (termios.B115200, termios.B460800)):
        iflag, oflag, cflag, lflag, ispeed, ospeed, _ = termios.tcgetattr(slave)
        assert cflag & termios.CLOCAL and cflag & termios.CREAD
        assert not lflag & (termios.ICANON | termios.ECHO | termios.ISIG)
        assert not oflag & termios.OPOST and not iflag & (termios.ICRNL | termios.IXON)
        assert ispeed == ospeed == speed
    for m, s in ports:
        os.close(m)
        os.close(s)


# The controller's frame (firmware_stub/README.md, "Frames and motors"): +phi right wing down,
# +theta nose down, +psi nose left. A measured rate in each sense must raise the board motors
# that oppose it (board numbering of ardrone2.md), through the sim HAL's measurement.
@pytest.mark.parametrize(
    "index,rate,raised",
    [
        (5, +0.5, (2, 3)),  # right-wing-down roll rate: the right side
        (6, -0.5, (3, 4)),  # nose-up pitch rate: the rear
        (7, -0.02, (1, 3)),  # nose-right yaw rate: the clockwise pair (k4 = 30: a small one)
    ],
    ids=["roll", "pitch", "yaw"],
)
def test_controller_frame_rates_raise_the_opposing_board_motors(host_firmware, index, rate, raised):
    hover = np.r_[1.0, np.zeros(7)]
    spun = hover.copy()
    spun[index] = rate
    ref = np.r_[1.05, np.zeros(11)]  # 5 cm below the reference: a collective to work with
    _, _, level = _sim_session(host_firmware, [(hover, ref, True), (hover, ref, True)])[1]
    _, _, pwm = _sim_session(host_firmware, [(hover, ref, True), (spun, ref, True)])[1]
    assert level.min() > 0 and pwm.max() < 500  # neither clamped
    d = pwm.astype(float) - level.astype(float)
    lowered = [m for m in (1, 2, 3, 4) if m not in raised]
    assert min(d[m - 1] for m in raised) > 0 and max(d[m - 1] for m in lowered) < 0


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP", "SIGPIPE", "SIGQUIT"])
def test_stop_signals_end_the_run_with_status_0(host_firmware, sig):
    """SIGHUP (the telnet session ends), SIGPIPE (a reader went away) and SIGQUIT stop the
    loop like SIGTERM (zeros sent, exit 0) instead of killing it mid-flight."""
    import signal
    import time

    p = subprocess.Popen(
        host_firmware.command("--hal", "sim"),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    time.sleep(0.2)  # waiting in its first read
    p.send_signal(getattr(signal, sig))
    assert p.wait(timeout=5) == 0
    p.stdin.close()
    p.stdout.close()
    p.stderr.close()


# --- the [motors] table: one thrust curve ------------------------------------------------------


def test_the_shipped_thrust_curve_hovers_the_vehicle_at_paparazzis_pwm():
    """ardrone2.md: Paparazzi caps PWM at 500 and hovers the 0.42 kg indoor-hull vehicle at
    about 0.655 of it."""
    cfg = laws.load_config(shipped_config_path("ardrone2"))
    m = cfg.motors
    assert m.pwm_max == 500
    assert 4 * m.thrust(0.655 * 500) == pytest.approx(cfg.vehicle.m * cfg.vehicle.g, rel=2e-3)
    assert m.f_max == pytest.approx(m.thrust(500)) and 4 * m.f_max > 2 * cfg.vehicle.m * 9.8
    defs = firmware.motor_defines(cfg)
    assert "-DFW_PWM_MAX=500" in defs and any(d.startswith("-DFW_THRUST_K2=") for d in defs)


def test_a_bad_motors_table_is_refused_naming_the_key(tmp_path):
    from asmcgen.errors import UserError

    text = shipped_config_path("ardrone2").read_text()
    for old, new, key in (
        ("pwm_max = 500", "pwm_max = 600", "motors.pwm_max"),
        ("pwm_max = 500", "pwm_max = 500.5", "motors.pwm_max"),
        ("pwm_max = 500", "pwm_mx = 500", "motors.pwm_mx"),
        ("thrust_k2 = 9.594e-6", "thrust_k2 = -1.0", "motors.thrust_k2"),
    ):
        assert old in text
        path = tmp_path / "c.toml"
        path.write_text(text.replace(old, new))
        with pytest.raises(UserError, match=key):
            laws.load_config(path)


# A thrust curve of the test's own: F = 1e-5 pwm^2 + 1e-3 pwm, capped at PWM 400, so one rotor
# delivers 1e-5 * 400^2 + 1e-3 * 400 = 2.0 N at most.
CURVE = "[motors]\npwm_max = 400\nthrust_k2 = 1e-5\nthrust_k1 = 1e-3\n"
CURVE_TOP = 1e-5 * 400**2 + 1e-3 * 400


def _with_curve(tmp_path, vehicle_extra):
    text = shipped_config_path("ardrone2").read_text().split("[motors]")[0]
    text = text.replace("[vehicle]\n", "[vehicle]\n" + vehicle_extra, 1)
    # the paper's scenario on 2 N rotors: the nominal flight may warn, the test is the mixer's
    text = text.replace("sample_time = 0.005", "sample_time = 0.005\nstrict = false", 1)
    path = tmp_path / "curve.toml"
    path.write_text(text + CURVE)
    return path


def test_thrust_max_is_the_motor_curve_or_the_configuration_is_refused(tmp_path):
    cfg = laws.load_config(_with_curve(tmp_path, f"thrust_max = {CURVE_TOP}\n"))
    assert CURVE_TOP == pytest.approx(2.0, rel=1e-12)
    assert firmware.rotor_range(cfg) == (0.0, pytest.approx(2.0, rel=1e-12))
    defs = firmware.motor_defines(cfg)
    assert "-DFW_THRUST_MIN=0.0" in defs and "-DFW_THRUST_MAX=2.0" in defs
    # without thrust_max the mixer's range is the curve at PWM 0 and at pwm_max
    bare = laws.load_config(_with_curve(tmp_path, ""))
    assert firmware.rotor_range(bare) == (0.0, pytest.approx(2.0, rel=1e-12))
    # thrust_max beyond what the curve gives at pwm_max: one line, exit 2, nothing written
    path = _with_curve(tmp_path, "thrust_max = 2.1\n")
    r = run_cli("generate", path, "-o", tmp_path / "out")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "vehicle.thrust_max: 2.1 N is not the [motors] curve's 2 N at pwm_max = 400" in r.stderr
    assert not (tmp_path / "out").exists()


def test_the_firmware_mixer_keeps_each_rotor_in_the_vehicles_thrust_range(tmp_path):
    """The firmware built from the configuration: its mixer's range is vehicle.thrust_min
    (0.3 N, an idle floor above the curve's 0 at PWM 0) to thrust_max (the curve's 2 N at
    PWM 400); a collective beyond it is clamped there with the attitude kept, and the PWMs are
    the curve inverted."""
    cfg = laws.load_config(_with_curve(tmp_path, "thrust_max = 2.0\nthrust_min = 0.3\n"))
    from asmcgen.codegen.render import write_atomically
    from asmcgen.pipeline import generate

    write_atomically(generate(cfg)[1], tmp_path / "ctrl")
    subprocess.run(
        [
            "make",
            "-s",
            "-C",
            str(firmware.firmware_dir()),
            "fake",
            f"BUILD={tmp_path / 'fw'}",
            f"CONTROLLER_DIR={tmp_path / 'ctrl'}",
            f"NAME={cfg.name}",
            f"FW_DEFS={' '.join(firmware.motor_defines(cfg))}",
        ],
        check=True,
        capture_output=True,
    )
    ffi = cffi.FFI()
    ffi.cdef(
        "typedef struct { float f_min, f_max; float k2, k1; uint16_t pwm_min, pwm_max; }"
        " mixer_params; mixer_params fw_motor_params(void);"
        " uint32_t mixer_forces(const mixer_params *p, const float U[4], float F[4]);"
        " uint16_t mixer_pwm(const mixer_params *p, float F);"
    )
    lib = ffi.dlopen(str(tmp_path / "fw" / "libfwfake.so"))
    p = ffi.new("mixer_params *", lib.fw_motor_params())
    assert (p.f_min, p.f_max) == (pytest.approx(0.3, rel=1e-6), pytest.approx(2.0, rel=1e-6))
    F = ffi.new("float[4]")
    # 10 N asked of four 2 N rotors, with a roll moment: attitude kept, collective clamped
    assert lib.mixer_forces(p, [10.0, 0.4, 0.0, 0.0], F) != 0
    assert max(F) == pytest.approx(2.0, rel=1e-6) and min(F) == pytest.approx(1.8, rel=1e-6)
    # nothing asked: every rotor at the idle floor
    lib.mixer_forces(p, [0.0, 0.0, 0.0, 0.0], F)
    assert list(F) == [pytest.approx(0.3, rel=1e-6)] * 4
    # PWMs from the curve: 2 N at 400; 0.3 N where 1e-5 x^2 + 1e-3 x = 0.3
    idle = (-1e-3 + math.sqrt(1e-6 + 4 * 1e-5 * 0.3)) / (2 * 1e-5)
    assert lib.mixer_pwm(p, 2.0) == 400 and lib.mixer_pwm(p, 0.3) == round(idle) == 130


def test_a_firmware_build_without_a_motors_table_is_refused(tmp_path):
    from asmcgen.errors import UserError

    with pytest.raises(UserError, match=r"\[motors\]"):
        firmware.build(laws.load_config(), "host", tmp_path)
    assert not any(tmp_path.iterdir())  # nothing half-written


def test_the_flight_sequence_takes_off_holds_and_lands_a_vertical_plant(fake, tmp_path):
    """The drone HAL, unchanged, on a vertical point mass (Newton, the ground at z = 0): thrust
    from the board's PWM through the [motors] curve, accelerometer and sonar in the raw units
    of ardrone2.md. `a` climbs to --alt, `l` lands and disarms on the ground."""
    cfg = laws.load_config(shipped_config_path("ardrone2"))
    mass, g, ts, alt = cfg.vehicle.m, 9.80665, 0.005, 0.8
    s = {"z": 0.0, "dz": 0.0, "f": g}  # f: specific force along z, m/s^2
    zs = []

    def frame(k):
        acc_z = round(2048 + 512 * s["f"] / g)  # neutral 2048, 512 LSB per g
        sonar = 0x8000 | round(880 + s["z"] / 0.00047)  # 880 counts at 0 m
        return nav_bytes(k & 0xFFFF, acc=(2048, 2048, acc_z), ultrasound=sonar)

    b = Boards(fake, frame=frame, operator={10: b"a\n", 1200: b"l"})
    speed_packet = b.on_write

    def on_write(fd, buf, n):
        rc = speed_packet(fd, buf, n)
        if fd == MOTORS and n == 5:
            thrust = sum(cfg.motors.thrust(p) for p in b.packets[-1][1])
            a = thrust / mass - g
            if s["z"] <= 0.0 and a < 0.0:  # resting on the ground
                a, s["dz"] = 0.0, 0.0
            s["f"] = a + g
            s["dz"] += a * ts
            s["z"] = max(0.0, s["z"] + s["dz"] * ts)
            zs.append(s["z"])
        return rc

    b._cb[1] = b.ffi.callback("int(int, const uint8_t *, size_t)", on_write)
    b.hooks = b.ffi.new("fake_hooks *", b._cb)
    log = tmp_path / "log.csv"
    assert b.run(b"--ticks", b"2200", b"--alt", str(alt).encode(), log=log) == 0
    status, _ = _status(log)
    z = np.array(zs)
    take_off = CALIBRATION + 10 + int(alt / 0.5 / ts)  # the 0.5 m/s ramp's end
    assert np.abs(z[take_off + 100 : 1200] - alt).max() < 0.1  # holds --alt within 0.1 m
    assert z.max() < alt + 0.15
    landed = next(i for i in range(1200, len(status)) if not status[i] & ARMED)
    assert z[landed] < 0.1 and landed < 1200 + int(alt / 0.3 / ts) + 200
    assert not (status[:landed] & 0x006E0000).any()  # no fault on the way


def test_the_low_16_bits_of_the_status_are_the_controllers_own(host_firmware):
    """failsafe.h: the low 16 bits of the firmware's status word carry the controller's status
    and nothing else: only bits the controller defines (laws/base.py's STATUS_BITS), and
    neither NONFINITE nor TILT_FLOOR while it flies level on finite samples, its command
    driven past the rotors by a reference 30 m above."""
    from asmcgen.laws.base import STATUS_BITS

    defined = sum(bit for bit, _ in STATUS_BITS.values())
    quiet = STATUS_BITS["NONFINITE"][0] | STATUS_BITS["TILT_FLOOR"][0]
    level, far = np.r_[1.0, np.zeros(7)], np.r_[31.0, np.zeros(11)]
    out = _sim_session(host_firmware, [(level, far, True)] * 4)
    assert any(u[0] > 0 for _, u, _ in out)  # the controller ran
    assert all(status & SATURATED for status, _, _ in out)  # README: 20, the mixer saturated
    for status, _, _ in out:
        assert status & ARMED and status & 0xFFFF & ~defined == 0, hex(status)
        assert status & quiet == 0, hex(status)
    # a sample tilted past the law's floor (cos phi cos theta = 0.07): the law clamps and says
    # so, and the firmware passes its bit on
    tilted = np.r_[1.0, 1.5, np.zeros(6)]
    status, u, _ = _sim_session(host_firmware, [(tilted, far, True)])[0]
    assert status & 0xFFFF == STATUS_BITS["TILT_FLOOR"][0], hex(status)


def test_the_log_has_one_row_per_tick_in_the_documented_columns(host_firmware, tmp_path):
    """README `--log`: one CSV line per tick, `tick, armed, status, z, phi, theta, psi, dz,
    dphi, dtheta, dpsi, U1..U4, pwm1..pwm4`: over the sim HAL, the measurement columns are the
    samples sent, and the rest what the tick wrote to the motors, disarmed and armed."""
    rng = np.random.default_rng(3)
    ref = np.r_[1.0, np.zeros(11)]
    frames = [(np.r_[1.0, rng.uniform(-0.1, 0.1, 7)].round(6), ref, k >= 2) for k in range(6)]
    data = b"".join(
        struct.pack("<4sIII8d12d", b"ASMI", k, int(arm), 0, *y, *ref)
        for k, (y, ref, arm) in enumerate(frames)
    )
    log = tmp_path / "log.csv"
    proc = subprocess.run(
        host_firmware.command("--hal", "sim", "--log", str(log)),
        input=data,
        capture_output=True,
        check=True,
    )
    lines = log.read_text().splitlines()
    names = ["tick", "armed", "status", "z", "phi", "theta", "psi", "dz", "dphi", "dtheta"]
    names += ["dpsi", "U1", "U2", "U3", "U4", "pwm1", "pwm2", "pwm3", "pwm4"]
    assert lines[0].split(",") == names and len(lines) == 1 + len(frames)
    for k, line in enumerate(lines[1:]):
        row = line.split(",")
        assert len(row) == len(names)
        _, tick, status, _, *rest = struct.unpack_from("<4sIII4d4H", proc.stdout, 56 * k)
        assert int(row[0]) == tick == k
        assert int(row[1]) == int(frames[k][2]) == int(bool(status & ARMED))
        assert row[2] == f"0x{status:08x}"
        assert [float(v) for v in row[3:11]] == list(frames[k][0])
        assert [float(v) for v in row[11:15]] == pytest.approx(rest[:4], rel=1e-8, abs=0)
        assert [int(v) for v in row[15:]] == list(rest[4:])
    assert any(float(v) != 0 for v in lines[-1].split(",")[11:15])  # the controller ran


def test_the_references_second_derivatives_reach_a_law_that_uses_them(tmp_path):
    """As above, with the LQR law, which (unlike ASMC) feeds forward ddz..ddpsi: each of the
    12 reference values reaches it in its own place."""
    cfg = laws.with_law(laws.load_config(shipped_config_path("ardrone2")), "lqr")
    build = firmware.build(cfg, "host", tmp_path / "fw")
    prog = laws.build(cfg)
    y = np.array([0.9, 0.04, -0.03, 0.2, 0.1, -0.05, 0.07, -0.02])
    ref = np.array([1.1, -0.06, 0.05, -0.1, 0.2, 0.03, -0.04, 0.01, 0.3, -0.2, 0.15, 0.08])
    law = prog.function()
    expected = np.array(law(y, ref, prog.initial_state(), prog.parameter_values())[0]).ravel()
    for i in range(8, 12):  # the law does use each of them
        moved = ref.copy()
        moved[i] += 0.5
        other = np.array(law(y, moved, prog.initial_state(), prog.parameter_values())[0])
        assert not np.allclose(other.ravel(), expected, rtol=1e-3, atol=0)
    status, u, _ = _sim_session(build, [(y, ref, True)])[0]
    assert status & ARMED
    assert u == pytest.approx(expected, rel=1e-5)


def test_a_failed_write_to_the_motors_stops_the_loop_at_once(host_firmware):
    """run.c: when the HAL cannot write the motors' commands, the firmware stops with status 1
    at that tick (it cannot stop motors it cannot reach by flying on): one message, not one a
    tick for every frame still to come."""
    frames = [(np.r_[1.0, np.zeros(7)], np.r_[1.0, np.zeros(11)], True)] * 20
    data = b"".join(
        struct.pack("<4sIII8d12d", b"ASMI", k, int(arm), 0, *y, *ref)
        for k, (y, ref, arm) in enumerate(frames)
    )
    with open("/dev/full", "wb") as full:
        proc = subprocess.run(
            host_firmware.command("--hal", "sim"), input=data, stdout=full, stderr=subprocess.PIPE
        )
    assert proc.returncode == 1
    assert proc.stderr.count(b"writing to the motors failed") == 1, proc.stderr


def test_each_measurement_and_reference_reaches_the_controller_in_its_own_place(host_firmware):
    """The sim HAL's frame carries y (8) and ref (12) in the order of the controller's fields:
    a first armed tick with a different value in every place commands what CasADi's own
    evaluation of the law gives for those values from the initial state."""
    cfg = laws.load_config(shipped_config_path("ardrone2"))
    prog = laws.build(cfg)
    y = np.array([0.9, 0.04, -0.03, 0.2, 0.1, -0.05, 0.07, -0.02])
    ref = np.array([1.1, -0.06, 0.05, -0.1, 0.2, 0.03, -0.04, 0.01, 0.3, -0.2, 0.15, 0.08])
    law = prog.function()
    expected = np.array(law(y, ref, prog.initial_state(), prog.parameter_values())[0]).ravel()
    out = _sim_session(host_firmware, [(y, ref, True)] * 3 + [(y, ref, False), (y, ref, True)])
    status, u, _ = out[0]
    assert status & ARMED
    assert u == pytest.approx(expected, rel=1e-5)
    # the law's state moves on from tick to tick; a fresh arm starts it again from the start
    assert not np.array_equal(out[2][1], u) and np.array_equal(out[4][1], u)


def test_a_controller_that_overflows_on_finite_samples_stops_the_motors_until_rearmed(
    tmp_path,
):
    """failsafe.h, bit 19: a step that returns the controller's NONFINITE (its results overflow
    although every sample is finite) is a fault: the motors stop and stay stopped, the fault
    latched, until a disarm and a new arm. The drone's own configuration leaves that guard to
    the firmware (`nonfinite = false`); a vehicle that keeps it flies this path."""
    import dataclasses

    from asmcgen.laws.base import STATUS_BITS

    cfg = laws.load_config(shipped_config_path("ardrone2"))
    cfg = dataclasses.replace(cfg, guards=dataclasses.replace(cfg.guards, nonfinite=True))
    build = firmware.build(cfg, "host", tmp_path / "fw")
    CONTROLLER = 1 << 19
    ground, ref = np.zeros(8), np.r_[1.0, np.zeros(11)]
    huge = ground.copy()
    huge[4] = 1e300  # a finite climb rate, infinite in the law's float
    frames = [(ground, ref, False)] + [(ground, ref, True)] * 2 + [(huge, ref, True)]
    frames += [(ground, ref, True)] * 2 + [(ground, ref, False), (ground, ref, True)]
    out = _sim_session(build, frames)
    for status, _, pwm in out[1:3]:
        assert status & CONTROLLER == 0 and pwm.min() > 0, hex(status)
    status, _, pwm = out[3]
    assert status & STATUS_BITS["NONFINITE"][0] and status & CONTROLLER, hex(status)
    assert not pwm.any()
    for status, _, pwm in out[4:6]:  # finite again, but latched
        assert status & CONTROLLER and not pwm.any(), hex(status)
    status, _, pwm = out[7]  # disarm and re-arm clears it
    assert status & CONTROLLER == 0 and pwm.min() > 0, hex(status)

"""The firmware's protocol code, mixer, failsafe, estimator and loop, compiled with gcc for the
host and driven from here: against hand-computed bit patterns, frames built independently in
Python, and physical invariants."""

import math
import struct
import subprocess

import cffi
import numpy as np
import pytest

from asmcgen import firmware, laws
from asmcgen.config import shipped_config_path


CDEF = """
void mb_speed_packet(const uint16_t pwm[4], uint8_t out[5]);
int mb_parse_speed_packet(const uint8_t in[5], uint16_t pwm[4]);
typedef struct {
    uint16_t seq; uint16_t acc[3]; int16_t gyro[3]; uint16_t temp_acc; uint16_t temp_gyro;
    uint16_t ultrasound; uint32_t pressure; uint16_t temp_pressure; int16_t mag[3];
} nav_frame;
typedef struct {
    uint8_t buf[60]; size_t len; uint32_t frames; uint32_t bad_checksums; uint32_t skipped_bytes;
} nav_parser;
void nav_parser_init(nav_parser *p);
int nav_parser_feed(nav_parser *p, const uint8_t *data, size_t n, size_t *used, nav_frame *frame);
typedef struct { float f_min, f_max; float k2, k1; uint16_t pwm_min, pwm_max; } mixer_params;
uint32_t mixer_forces(const mixer_params *p, const float U[4], float F[4]);
void mixer_unmix(const float F[4], float U[4]);
uint16_t mixer_pwm(const mixer_params *p, float F);
float mixer_thrust(const mixer_params *p, uint16_t pwm);
typedef struct { int armed; uint32_t faults; } failsafe;
void failsafe_init(failsafe *s);
int failsafe_arm(failsafe *s, int requested);
int failsafe_check(failsafe *s, uint32_t faults);
typedef struct {
    float phi, theta, psi; float dphi, dtheta, dpsi; float z, dz;
    float gyro_bias[3]; float acc_bias[3]; unsigned calibrated;
} estimator;
void estimator_init(estimator *e);
int estimator_update(estimator *e, const nav_frame *f, float dt);
"""
STALE, NONFINITE, ARMED = 1 << 17, 1 << 18, 1 << 16


@pytest.fixture(scope="module")
def fw(tmp_path_factory):
    build = tmp_path_factory.mktemp("proto")
    subprocess.run(["make", "-s", "-C", str(firmware.firmware_dir()), "proto", f"BUILD={build}"],
                   check=True, capture_output=True)
    ffi = cffi.FFI()
    ffi.cdef(CDEF)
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
    assert _packet(fw, [1, 2, 3, 4]) == bytes([0b00100000, 0b00010000, 0b00010000,
                                               0b00001100, 0b00001000])
    for pwm in ([300, 17, 511, 256], [128, 64, 32, 16]):
        bits = "001" + "".join(format(v, "09b") for v in pwm) + "0"
        assert _packet(fw, pwm) == int(bits, 2).to_bytes(5, "big")
    assert _packet(fw, [600, 0, 0, 1000]) == _packet(fw, [511, 0, 0, 511])   # clamped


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

def nav_bytes(seq, acc=(2048, 2048, 2560), gyro=(0, 0, 0), ultrasound=0x8000 | 3000,
              pressure=0x12345678, mag=(10, -20, 30), checksum_delta=0):
    """A 60-byte frame built from the layout of firmware_stub/README.md."""
    words = [0x3A, seq, *acc, *(g & 0xFFFF for g in gyro), 300, 310, ultrasound]
    words += [0] * 11                                        # echo fields, words 11..21
    words += [pressure >> 16, pressure & 0xFFFF, 400]        # pressure, high half first
    words += [mag[1] & 0xFFFF, mag[0] & 0xFFFF, mag[2] & 0xFFFF, 0]
    assert len(words) == 29
    words.append((sum(words[1:]) + checksum_delta) & 0xFFFF)
    return struct.pack("<30H", *words)


def _feed(fw, data, parser=None, chunk=None):
    ffi, lib = fw
    p = parser or ffi.new("nav_parser *")
    if parser is None:
        lib.nav_parser_init(p)
    frames, used, f = [], ffi.new("size_t *"), ffi.new("nav_frame *")
    pieces = [data] if chunk is None else [data[i:i + chunk] for i in range(0, len(data), chunk)]
    for piece in pieces:
        off = 0
        while off < len(piece):
            got = lib.nav_parser_feed(p, piece[off:], len(piece) - off, used, f)
            off += used[0]
            if got:
                frames.append((f.seq, tuple(f.acc), tuple(f.gyro), f.ultrasound, f.pressure,
                               tuple(f.mag)))
    return frames, p


def test_a_valid_frame_is_decoded(fw):
    frames, p = _feed(fw, nav_bytes(7, gyro=(-5, 12, -300)))
    assert frames == [(7, (2048, 2048, 2560), (-5, 12, -300), 0x8000 | 3000, 0x12345678,
                       (10, -20, 30))]
    assert p.frames == 1 and p.bad_checksums == 0 and p.skipped_bytes == 0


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
    garbage[1] = garbage[1][:50] + b"\x3a\x00" + garbage[1][50:]   # a false frame start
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
        assert flags == 1                                         # only the collective moved
        assert np.all(F >= p.f_min - 1e-6) and np.all(F <= p.f_max + 1e-6)
        np.testing.assert_allclose(back[1:], U[1:], atol=2e-6)    # U2..U4 kept exactly
        assert abs(back[0] - U[0]) > 1e-3
    flags, F, back = _mix(fw, p, [4.0, 5.0, 0.0, 0.0])           # more than the motors can do
    assert flags == 3 and np.all(F >= p.f_min - 1e-6) and np.all(F <= p.f_max + 1e-6)
    assert back[1] > 0 and abs(back[2]) < 1e-6 and abs(back[3]) < 1e-6   # direction kept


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
    assert lib.failsafe_check(s, 0) == 0                   # never armed: motors off
    assert lib.failsafe_arm(s, 1) == 1 and lib.failsafe_check(s, 0) == 1
    assert lib.failsafe_arm(s, 1) == 0                     # still armed, no re-initialization
    assert lib.failsafe_check(s, STALE) == 0
    assert lib.failsafe_check(s, 0) == 0                   # latched
    lib.failsafe_arm(s, 0)
    assert lib.failsafe_arm(s, 1) == 1 and lib.failsafe_check(s, 0) == 1   # re-armed: cleared


def test_estimator_finds_the_tilt_that_the_accelerometer_sees(fw):
    ffi, lib = fw
    e, f = ffi.new("estimator *"), ffi.new("nav_frame *")
    lib.estimator_init(e)
    f.acc = [2048, 2048, 2048 + 512]                      # level: +1 g on z
    f.gyro = [3, -2, 1]                                   # a bias, removed by the calibration
    f.ultrasound = 0x8000 | 3000                          # 1 m
    while lib.estimator_update(e, f, 0.005) == 0:
        pass
    for _ in range(400):
        lib.estimator_update(e, f, 0.005)
    assert abs(e.phi) < 1e-5 and abs(e.theta) < 1e-5 and abs(e.dpsi) < 1e-5
    assert e.z == pytest.approx(1.0, abs=0.01)
    roll = 0.2                                            # now rolled by 0.2 rad, at rest
    f.acc = [2048, 2048 + round(512 * math.sin(roll)), 2048 + round(512 * math.cos(roll))]
    for _ in range(2000):
        lib.estimator_update(e, f, 0.005)
    assert e.phi == pytest.approx(math.atan2(round(512 * math.sin(roll)),
                                             round(512 * math.cos(roll))), abs=1e-4)


# --- the host build of the whole firmware ------------------------------------------------------

@pytest.fixture(scope="module")
def host_firmware(tmp_path_factory):
    cfg = laws.load_config(shipped_config_path("ardrone2"))
    return firmware.build(cfg, "host", tmp_path_factory.mktemp("fw-host"))


def test_loop_keeps_its_period_and_counts_overruns(host_firmware):
    out = subprocess.run(host_firmware.command("--loop-test", "100"), capture_output=True,
                         text=True, check=True).stdout.split()
    elapsed, overruns = float(out[out.index("elapsed") + 1]), int(out[out.index("overruns") + 1])
    assert overruns == 0 and 0.5 - 0.005 <= elapsed < 0.75      # 100 ticks of 5 ms
    out = subprocess.run(host_firmware.command("--loop-test", "20", "--work-us", "7000"),
                         capture_output=True, text=True, check=True).stdout.split()
    assert int(out[out.index("overruns") + 1]) == 20            # 7 ms of work per 5 ms tick


def _sim_session(build, frames):
    """Feed (y, ref, arm) frames to the firmware's sim HAL; returns (status, U, pwm) per tick."""
    data = b"".join(struct.pack("<4sIII8d12d", b"ASMI", k, int(arm), 0, *y, *ref)
                    for k, (y, ref, arm) in enumerate(frames))
    proc = subprocess.run(build.command("--hal", "sim"), input=data, capture_output=True,
                          check=True)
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
    frames = ([(hover, ref, False)] * 3 + [(hover, ref, True)] * 3 + [(bad, ref, True)]
              + [(hover, ref, True)] * 3 + [(hover, ref, False), (hover, ref, True)])
    out = _sim_session(host_firmware, frames)
    for status, u, pwm in out[:3]:                       # disarmed: nothing runs
        assert status & ARMED == 0 and not u.any() and not pwm.any()
    for status, u, pwm in out[3:6]:                      # armed: the controller commands
        assert status & ARMED and u[0] > 0 and pwm.min() > 0
    for status, u, pwm in out[6:10]:                     # NaN: stopped, latched
        assert status & NONFINITE and not pwm.any()
    status, u, pwm = out[11]                             # disarm and re-arm clears it
    assert status & NONFINITE == 0 and pwm.min() > 0

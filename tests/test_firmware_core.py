"""The firmware's core (navdata, estimator, mixer, failsafe, flight sequence, motor board)
through libfwproto.so, each behaviour checked against an expectation built here from the facts:
frames laid out word by word from the table of /work/shared/target/ardrone2.md, sensor scales
(512 LSB per g, 16.4 LSB per deg/s), the kinematics of a known rotation or tilt, eq. (14) of the
paper written out again, the allocation's limits, and the constants of firmware_stub/README.md."""

import math
import struct
import subprocess

import cffi
import numpy as np
import pytest

from asmcgen import firmware
from firmware_cdef import proto_cdef

# firmware_stub/failsafe.h, README "Failsafe"
ARMED, STALE, NONFINITE, CONTROLLER = 1 << 16, 1 << 17, 1 << 18, 1 << 19
SATURATED, CUTOUT, TILT = 1 << 20, 1 << 21, 1 << 22
G = 9.80665
DT = 0.005  # the navboard's frame period (ardrone2.md: ~200 Hz)
ACC_LSB_PER_G, GYRO_LSB_PER_DPS = 512.0, 16.4
CALIBRATION = 200  # README "Estimator": the first 200 frames give the biases
ALPHA = 0.98  # README "Estimator": gyro weight per sample


@pytest.fixture(scope="module")
def fw(tmp_path_factory):
    build = tmp_path_factory.mktemp("proto_core")
    subprocess.run(
        ["make", "-s", "-C", str(firmware.firmware_dir()), "proto", f"BUILD={build}"],
        check=True,
        capture_output=True,
    )
    ffi = cffi.FFI()
    ffi.cdef(proto_cdef())
    return ffi, ffi.dlopen(str(build / "libfwproto.so"))


# --- navigation frame, from the table of ardrone2.md -------------------------------------------

FIELDS = dict(
    seq=4321,
    acc=(2101, 1999, 2583),
    gyro=(-17, 230, -4095),
    temp_acc=0x0A1B,
    temp_gyro=0x0C2D,
    ultrasound=0x8000 | 1234,
    echo=(11, 12, 13, 14, 15, 16, 17, 18),
    sum_echo=0x0003BEEF,
    gradient=-321,
    echo_init=5,
    pressure=0x0002C3D4,
    temp_pressure=0x5E6F,
    mag=(-111, 222, -333),
)


def frame_bytes(f=FIELDS, checksum_delta=0):
    """60 bytes, written byte by byte (little-endian words) from the table, without the
    firmware's word helpers: each field at its word, the BMP180's bytes MSB first, the
    magnetometer y, x, z, the checksum the sum of words 1..28 modulo 2^16."""
    b = bytearray(60)

    def put(word, value):
        value &= 0xFFFF
        b[2 * word], b[2 * word + 1] = value & 0xFF, value >> 8

    put(0, 0x3A)
    put(1, f["seq"])
    for i in range(3):
        put(2 + i, f["acc"][i])
        put(5 + i, f["gyro"][i])
    put(8, f["temp_acc"])
    put(9, f["temp_gyro"])
    put(10, f["ultrasound"])
    for i in range(8):
        put(11 + i, f["echo"][i])
    put(19, f["sum_echo"])  # low word first
    put(20, f["sum_echo"] >> 16)
    put(21, f["gradient"])
    put(22, f["echo_init"])
    # pressure, 32 bits little-endian, except that its bytes 0 and 1 carry the value MSB first
    p = f["pressure"]
    b[46], b[47], b[48], b[49] = (p >> 8) & 0xFF, p & 0xFF, (p >> 16) & 0xFF, (p >> 24) & 0xFF
    t = f["temp_pressure"]
    b[50], b[51] = t >> 8, t & 0xFF  # MSB first likewise
    put(26, f["mag"][1])  # y
    put(27, f["mag"][0])  # x
    put(28, f["mag"][2])  # z
    total = sum(b[2 * w] | (b[2 * w + 1] << 8) for w in range(1, 29))
    put(29, total + checksum_delta)
    return bytes(b)


def decoded(fr):
    return dict(
        seq=fr.seq,
        acc=tuple(fr.acc),
        gyro=tuple(fr.gyro),
        temp_acc=fr.temp_acc,
        temp_gyro=fr.temp_gyro,
        ultrasound=fr.ultrasound,
        echo=tuple(fr.echo),
        sum_echo=fr.sum_echo,
        gradient=fr.gradient,
        echo_init=fr.echo_init,
        pressure=fr.pressure,
        temp_pressure=fr.temp_pressure,
        mag=tuple(fr.mag),
    )


def feed_all(fw, data, chunk=None):
    ffi, lib = fw
    p = ffi.new("nav_parser *")
    lib.nav_parser_init(p)
    used, fr, out, sizes = ffi.new("size_t *"), ffi.new("nav_frame *"), [], []
    pieces = [data] if chunk is None else [data[i : i + chunk] for i in range(0, len(data), chunk)]
    for piece in pieces:
        off = 0
        while off < len(piece):
            got = lib.nav_parser_feed(p, piece[off:], len(piece) - off, used, fr)
            off += used[0]
            if got:
                out.append(decoded(fr))
                sizes.append(off)
    return out, p, sizes


def test_every_field_of_the_frame_decodes_from_its_word(fw):
    ffi, lib = fw
    data = frame_bytes()
    assert data[46:48] == bytes([0xC3, 0xD4]) and data[50:52] == bytes([0x5E, 0x6F])
    fr = ffi.new("nav_frame *")
    lib.nav_decode(data, fr)
    assert decoded(fr) == FIELDS
    frames, p, _ = feed_all(fw, data)
    assert frames == [FIELDS]
    assert (p.frames, p.bad_checksums, p.skipped_bytes, p.len) == (1, 0, 0, 0)


def test_the_checksum_is_the_sum_of_words_1_to_28_modulo_2_16(fw):
    _, lib = fw
    big = dict(FIELDS, acc=(0xFFFF, 0xFFFE, 0xFFFD), echo=(0xFFFF,) * 8, mag=(-1, -2, -3))
    data = frame_bytes(big)
    words = struct.unpack("<30H", data)
    assert sum(words[1:29]) > 0xFFFF  # the sum does wrap
    assert lib.nav_checksum(data) == sum(words[1:29]) % 65536 == words[29]
    # word 0 and word 29 are outside the sum
    assert lib.nav_checksum(bytes([0x3B]) + data[1:58] + b"\x00\x00") == words[29]
    frames, _, _ = feed_all(fw, data)
    assert len(frames) == 1 and frames[0]["echo"] == (0xFFFF,) * 8


@pytest.mark.parametrize("chunk", [None, 1, 13])
def test_back_to_back_frames_all_decode_and_skip_nothing(fw, chunk):
    frames = [dict(FIELDS, seq=s, gyro=(s, -s, 2 * s)) for s in (100, 101, 102)]
    data = b"".join(frame_bytes(f) for f in frames)
    got, p, sizes = feed_all(fw, data, chunk)
    assert got == frames
    assert (p.frames, p.bad_checksums, p.skipped_bytes, p.len) == (3, 0, 0, 0)
    if chunk is None:
        assert sizes == [60, 120, 180]  # each frame returned on its last byte


def test_garbage_and_a_bad_frame_are_counted_exactly(fw):
    garbage = bytes([0x11, 0x22, 0x33, 0x00, 0x44])  # no 0x3A anywhere
    bad = frame_bytes(dict(FIELDS, seq=7), checksum_delta=1)
    good = frame_bytes(dict(FIELDS, seq=8))
    got, p, _ = feed_all(fw, garbage + bad + good)
    assert [f["seq"] for f in got] == [8]
    assert p.frames == 1 and p.bad_checksums == 1
    # the garbage, then the bad frame up to the next 0x3A 0x00 inside it; nothing of the good one
    start = bad.find(b"\x3a\x00", 1)
    skipped = len(garbage) + (start if start > 0 else len(bad))
    assert p.skipped_bytes == skipped


def test_a_byte_that_cannot_open_a_frame_is_dropped_as_it_comes(fw):
    """ardrone2.md: every frame opens with 0x3A 0x00. A byte other than 0x3A is skipped (and
    counted) on arrival, without waiting for the next; a 0x3A is held until the byte after it
    shows whether it opens a frame."""
    ffi, lib = fw
    p, used, fr = ffi.new("nav_parser *"), ffi.new("size_t *"), ffi.new("nav_frame *")
    lib.nav_parser_init(p)
    for k, (byte, skipped, held) in enumerate(
        [(0x00, 1, 0), (0x55, 2, 0), (0x3A, 2, 1), (0x01, 4, 0), (0x3A, 4, 1), (0x00, 4, 2)]
    ):
        assert lib.nav_parser_feed(p, bytes([byte]), 1, used, fr) == 0 and used[0] == 1
        assert (p.skipped_bytes, p.len) == (skipped, held), k


def test_a_stray_0x3a_before_a_frame_costs_one_byte_whatever_the_buffer_held(fw):
    """ardrone2.md: a frame opens with the size word 0x3A 0x00. A lone 0x3A just before a frame
    (0x3A 0x3A 0x00 ...) is skipped, and the frame is read: the parser decides on the bytes it
    holds, never on what its buffer held before (poisoned here with 0xFF beyond them)."""
    ffi, lib = fw
    good = frame_bytes(dict(FIELDS, seq=9))
    for chunk in (None, 1):
        p = ffi.new("nav_parser *")
        lib.nav_parser_init(p)
        for k in range(len(p.buf)):
            p.buf[k] = 0xFF
        used, fr, got = ffi.new("size_t *"), ffi.new("nav_frame *"), []
        data = b"\x3a" + good
        pieces = [data] if chunk is None else [data[i : i + 1] for i in range(len(data))]
        for piece in pieces:
            if lib.nav_parser_feed(p, piece, len(piece), used, fr):
                got.append(decoded(fr)["seq"])
        assert got == [9] and (p.frames, p.bad_checksums, p.skipped_bytes) == (1, 0, 1), chunk


def test_sequence_gaps_count_frame_periods_up_to_16(fw):
    ffi, lib = fw
    s = ffi.new("nav_seq *")
    lib.nav_seq_init(s)
    got = [lib.nav_seq_advance(s, q) for q in (10, 11, 27, 44, 44, 43, 65535, 3)]
    # the first frame: 1; +1; +16 kept; +17 is too long a gap: 1; repeat 0; a jump back 1;
    # 65535 is a jump forward of 65492: 1; 65535 -> 3 is a wrapped gap of 4
    assert got == [1, 1, 16, 1, 0, 1, 1, 4]
    assert s.repeats == 1
    for first in (0, 9, 40):  # whatever its number, the first frame is one period
        lib.nav_seq_init(s)
        assert lib.nav_seq_advance(s, first) == 1 and s.repeats == 0


def test_sonar_range_limit_and_zero(fw):
    _, lib = fw
    below = 880 + int(2.2 / 0.00047)  # 2.19960 m
    assert (below - 880) * 0.00047 < 2.2 < (below + 1 - 880) * 0.00047  # the last count below
    assert lib.nav_sonar_height(0x8000 | below) == pytest.approx((below - 880) * 0.00047, rel=1e-6)
    assert lib.nav_sonar_usable(0x8000 | below)
    assert not lib.nav_sonar_usable(0x8000 | (below + 1))  # 2.2002 m
    assert lib.nav_sonar_height(0x8000 | 800) == pytest.approx(-80 * 0.00047, rel=1e-6)
    # below its zero the height is negative: no surface is there (README "Estimator")
    assert lib.nav_sonar_usable(0x8000 | 880)
    assert not lib.nav_sonar_usable(0x8000 | 879)
    assert not lib.nav_sonar_usable(0x8000 | 0)  # -0.41 m
    assert not lib.nav_sonar_usable(880 + 100)  # no new-echo bit


# --- estimator ---------------------------------------------------------------------------------


def raw_frame(ffi, acc=(2048, 2048, 2560), gyro=(0, 0, 0), ultrasound=0):
    f = ffi.new("nav_frame *")
    f.acc, f.gyro, f.ultrasound = list(acc), list(gyro), ultrasound
    return f


def acc_at(phi, theta, bias=(2048, 2048, 2048), g_counts=1.0):
    """Raw accelerometer counts of a vehicle at rest at roll phi, pitch theta: the specific
    force is +1 g along world up, in the body frame (x forward, y left, z up; +phi right wing
    down about +x, +theta nose down about +y) R_y(theta)^T R_x(phi)^T e_z."""
    up = (
        np.array(
            [-math.sin(theta), math.sin(phi) * math.cos(theta), math.cos(phi) * math.cos(theta)]
        )
        * g_counts
    )
    return tuple(int(round(b + ACC_LSB_PER_G * u)) for b, u in zip(bias, up))


def calibrated(fw, acc=(2048, 2048, 2560), gyro=(0, 0, 0), ultrasound=0):
    ffi, lib = fw
    e = ffi.new("estimator *")
    lib.estimator_init(e)
    f = raw_frame(ffi, acc, gyro, ultrasound)
    for _ in range(CALIBRATION):
        assert lib.estimator_update(e, f, DT) == 0
    return e


def test_calibration_is_the_running_mean_of_200_different_samples(fw):
    ffi, lib = fw
    e = ffi.new("estimator *")
    lib.estimator_init(e)
    rng = np.random.default_rng(16)
    gyro = rng.integers(-40, 41, (CALIBRATION, 3))
    acc = rng.integers(-6, 7, (CALIBRATION, 3)) + np.array([2040, 2050, 2565])
    for k in range(CALIBRATION):
        assert lib.estimator_update(e, raw_frame(ffi, acc[k], gyro[k]), DT) == 0
        assert e.calibrated == k + 1
    np.testing.assert_allclose(list(e.gyro_bias), gyro.mean(axis=0), atol=1e-3)
    np.testing.assert_allclose(list(e.acc_bias), acc.mean(axis=0), atol=1e-2)
    # the 201st frame is the first measurement
    assert lib.estimator_update(e, raw_frame(ffi, acc[0], gyro[0]), DT) == 1


def test_body_rates_and_specific_force_use_the_published_scales(fw):
    ffi, lib = fw
    bias = (7, -3, 12)
    e = calibrated(fw, gyro=bias)
    counts = (164, -328, 82)  # 10, -20, 5 deg/s at 16.4 LSB per deg/s
    f = raw_frame(
        ffi, acc=(2048 + 256, 2048 - 128, 2560 + 512), gyro=[b + c for b, c in zip(bias, counts)]
    )
    rates, acc = ffi.new("float[3]"), ffi.new("float[3]")
    lib.estimator_body(e, f, rates, acc)
    np.testing.assert_allclose(list(rates), np.radians([10.0, -20.0, 5.0]), rtol=1e-5)
    # 512 LSB per g, offsets from the level reading (+1 g on z at rest)
    np.testing.assert_allclose(list(acc), [0.5 * G, -0.25 * G, 2.0 * G], rtol=1e-5)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_known_rate_integrates_to_its_angle(fw, axis):
    """Level accelerometer, a constant body rate on one axis from t = 0: the angle follows
    the complementary filter (roll, pitch: gyro weight 0.98 per sample, the accelerometer
    saying level) or the plain integral (yaw), and the Euler rate is the body rate."""
    ffi, lib = fw
    bias = (5, -9, 2)
    e = calibrated(fw, gyro=bias)
    rate_dps = 30.0
    gyro = list(bias)
    gyro[axis] += round(rate_dps * GYRO_LSB_PER_DPS)  # 492 counts
    rate = math.radians((gyro[axis] - bias[axis]) / GYRO_LSB_PER_DPS)
    f = raw_frame(ffi, acc=(2048, 2048, 2560), gyro=gyro)
    expected = 0.0
    n = 40
    for _ in range(n):
        lib.estimator_update(e, f, DT)
        if axis == 2:
            expected += DT * rate
        else:
            expected = ALPHA * (expected + DT * rate)  # toward the accelerometer's 0
    got = [e.phi, e.theta, e.psi][axis]
    assert got == pytest.approx(expected, rel=2e-3)
    assert expected > 0.02
    others = [a for i, a in enumerate([e.phi, e.theta, e.psi]) if i != axis]
    if axis == 0:  # a roll rate with theta = 0 leaves pitch and yaw alone
        assert max(map(abs, others)) < 1e-6
    assert [e.dphi, e.dtheta, e.dpsi][axis] == pytest.approx(
        rate if axis != 1 else rate * math.cos(e.phi), rel=1e-3
    )


def euler_rates(phi, theta, p, q, r):
    """Z-Y-X Euler-angle rates from body rates (eq. 14 of the paper)."""
    return (
        p + math.sin(phi) * math.tan(theta) * q + math.cos(phi) * math.tan(theta) * r,
        math.cos(phi) * q - math.sin(phi) * r,
        (math.sin(phi) * q + math.cos(phi) * r) / math.cos(theta),
    )


@pytest.mark.parametrize("phi, theta", [(0.3, 0.2), (-0.25, -0.35)])
def test_euler_rates_at_a_tilt_follow_eq_14(fw, phi, theta):
    ffi, lib = fw
    e = calibrated(fw)
    tilted = raw_frame(ffi, acc=acc_at(phi, theta))
    for _ in range(1500):  # settle on the accelerometer's tilt
        lib.estimator_update(e, tilted, DT)
    assert e.phi == pytest.approx(phi, abs=3e-3) and e.theta == pytest.approx(theta, abs=3e-3)
    counts = (82, -164, 246)
    w = [math.radians(c / GYRO_LSB_PER_DPS) for c in counts]
    phi0, theta0 = e.phi, e.theta
    lib.estimator_update(e, raw_frame(ffi, acc=acc_at(phi, theta), gyro=counts), DT)
    np.testing.assert_allclose([e.dphi, e.dtheta, e.dpsi], euler_rates(phi0, theta0, *w), rtol=1e-4)


@pytest.mark.parametrize("phi, theta", [(0.0, 0.3), (0.0, -0.3), (0.25, 0.0), (-0.2, 0.15)])
def test_the_accelerometer_tilt_is_found_in_roll_and_in_pitch(fw, phi, theta):
    ffi, lib = fw
    e = calibrated(fw)
    f = raw_frame(ffi, acc=acc_at(phi, theta))
    for _ in range(1500):
        lib.estimator_update(e, f, DT)
    # a 12-bit reading at 512 LSB per g carries the angle to about 2 mrad
    assert e.phi == pytest.approx(phi, abs=3e-3) and e.theta == pytest.approx(theta, abs=3e-3)
    # the filter's time constant: after one sample 2 % of the way from level
    e2 = calibrated(fw)
    lib.estimator_update(e2, f, DT)
    assert e2.theta == pytest.approx((1 - ALPHA) * theta, abs=1e-4)
    assert e2.phi == pytest.approx((1 - ALPHA) * phi, abs=1e-4)


def test_vertical_acceleration_integrates_to_height(fw):
    """No sonar echo: 2 g of specific force along z at level is 1 g upward, so z = g t^2 / 2
    and dz = g t after n frames."""
    ffi, lib = fw
    e = calibrated(fw)
    f = raw_frame(ffi, acc=(2048, 2048, 2560 + 512))
    n = 100
    for _ in range(n):
        lib.estimator_update(e, f, DT)
    t = n * DT
    assert e.dz == pytest.approx(G * t, rel=1e-4)
    assert e.z == pytest.approx(0.5 * G * t * t, rel=1e-4)


def test_sonar_height_is_tilt_compensated(fw):
    ffi, lib = fw
    raw = 880 + 2128  # 1.00016 m along the body's z
    e = calibrated(fw, ultrasound=0x8000 | raw)
    assert e.z == pytest.approx((raw - 880) * 0.00047, abs=1e-6) and e.sonar_valid
    phi, theta = 0.3, -0.25
    f = raw_frame(ffi, acc=acc_at(phi, theta), ultrasound=0x8000 | raw)
    for _ in range(3000):
        lib.estimator_update(e, f, DT)
    assert e.z == pytest.approx((raw - 880) * 0.00047 * math.cos(phi) * math.cos(theta), abs=2e-3)
    # the rounded counts leave a vertical acceleration b = |a| - g once the attitude has
    # settled along the specific force; the observer's steady velocity is then b GAIN_Z/GAIN_DZ
    rates, acc = ffi.new("float[3]"), ffi.new("float[3]")
    lib.estimator_body(e, f, rates, acc)
    b = math.sqrt(sum(a * a for a in acc)) - G
    assert e.dz == pytest.approx(b * GAIN_Z / GAIN_DZ, abs=1e-3)


SONAR_GATE_M, SONAR_LOST_FRAMES = 0.25, 100  # README "Altitude failsafe"
GAIN_Z, GAIN_DZ = 0.1, 0.1  # README "Estimator"


def test_a_sonar_echo_beyond_the_gate_changes_nothing_and_ages(fw):
    """Hovering at 1 m: an echo 0.7 m off (0.3 m) is rejected and the estimate keeps its value;
    one 0.2 m off is taken with the gains of the README; the age counts frames since an
    accepted echo."""
    ffi, lib = fw
    one = 880 + 2128  # 1.00016 m
    e = calibrated(fw, ultrasound=0x8000 | one)
    h1 = (one - 880) * 0.00047
    assert e.z == pytest.approx(h1, abs=1e-6) and e.sonar_age == 0
    assert e.sonar_valid == 1 and e.sonar_m == pytest.approx(h1, abs=1e-6)  # estimator.h: 1
    wrong = raw_frame(ffi, ultrasound=0x8000 | (880 + 638))  # 0.2999 m
    for k in range(1, 41):
        lib.estimator_update(e, wrong, DT)
        assert e.sonar_age == k and e.sonar_gated == k
    assert e.z == pytest.approx(h1, abs=1e-5) and abs(e.dz) < 1e-5
    assert e.sonar_m == pytest.approx(h1, abs=1e-6)
    near = 880 + 2128 - 426  # 0.8 m: 0.2 m off, inside the gate
    lib.estimator_update(e, raw_frame(ffi, ultrasound=0x8000 | near), DT)
    r = (near - 880) * 0.00047 - h1
    assert e.z == pytest.approx(h1 + GAIN_Z * r, abs=1e-5)
    assert e.dz == pytest.approx(GAIN_DZ * r, abs=1e-5)
    assert e.sonar_age == 0 and e.sonar_gated == 40
    # before a take-off the newest echo in range re-seeds the estimate, gate or not
    for _ in range(3):
        lib.estimator_update(e, wrong, DT)
    lib.estimator_update(e, raw_frame(ffi), DT)  # no new echo: one frame old
    lib.estimator_reseed_altitude(e)
    assert e.z == pytest.approx(638 * 0.00047, abs=1e-4) and e.dz == 0.0
    assert e.sonar_age == 1 and e.sonar_m == pytest.approx(638 * 0.00047, abs=1e-6)


@pytest.mark.parametrize(
    "frames, reseeds", [(SONAR_LOST_FRAMES - 1, True), (SONAR_LOST_FRAMES, False)]
)
def test_a_fresh_arm_reseeds_only_from_an_echo_of_the_last_100_frames(fw, frames, reseeds):
    """README "Altitude failsafe": a fresh arm re-seeds the altitude from the newest echo in
    range; if none came in the last 100 frames it does not (the altitude is lost)."""
    ffi, lib = fw
    one = 880 + 2128  # 1.00016 m
    e = calibrated(fw, ultrasound=0x8000 | one)
    for _ in range(frames):
        lib.estimator_update(e, raw_frame(ffi), DT)  # level, at rest, no new echo
    e.z, e.dz, e.sonar_m, e.sonar_valid = 0.5, 0.25, 0.0, 0  # an estimate left wrong
    lib.estimator_reseed_altitude(e)
    if reseeds:
        h = (one - 880) * 0.00047
        assert (e.z, e.dz) == (pytest.approx(h, abs=1e-6), 0.0)
        assert (e.sonar_m, e.sonar_valid, e.sonar_age) == (pytest.approx(h, abs=1e-6), 1, frames)
    else:
        assert (e.z, e.dz) == (0.5, 0.25) and lib.failsafe_altitude_lost(e.sonar_age, e.z)


def test_the_altitude_is_lost_after_100_frames_or_above_the_sonar_range(fw):
    _, lib = fw
    assert not lib.failsafe_altitude_lost(SONAR_LOST_FRAMES - 1, 1.0)
    assert lib.failsafe_altitude_lost(SONAR_LOST_FRAMES, 1.0)
    assert not lib.failsafe_altitude_lost(0, 2.2)
    assert lib.failsafe_altitude_lost(0, 2.21)
    assert lib.failsafe_altitude_lost(0, float("nan"))


def test_no_echo_yet_counts_as_lost(fw):
    ffi, lib = fw
    e = ffi.new("estimator *")
    lib.estimator_init(e)
    assert lib.failsafe_altitude_lost(e.sonar_age, 0.0)
    for _ in range(10):  # an arm 10 frames into the calibration, no echo yet: nothing to use
        lib.estimator_update(e, raw_frame(ffi), DT)
    lib.estimator_reseed_altitude(e)
    assert not e.sonar_valid and lib.failsafe_altitude_lost(e.sonar_age, e.z)


@pytest.mark.parametrize(
    "angle, counts",
    [(math.pi / 2, True), (math.radians(75), True), (math.radians(60), False), (0.0, False)],
)
def test_accelerometer_far_from_body_z_is_counted_per_frame(fw, angle, counts):
    """README: more than 1.2 rad (68.8 deg) from body z, counted frame by frame."""
    ffi, lib = fw
    for phi, theta in ((angle, 0.0), (0.0, angle)):
        e = calibrated(fw)
        f = raw_frame(ffi, acc=acc_at(phi, theta))
        for k in range(1, 7):
            lib.estimator_update(e, f, DT)
            assert e.acc_tilt_frames == (k if counts else 0)
        lib.estimator_update(e, raw_frame(ffi), DT)  # one level frame resets the count
        assert e.acc_tilt_frames == 0


def test_free_fall_is_not_a_tilt(fw):
    ffi, lib = fw
    e = calibrated(fw)
    f = raw_frame(ffi, acc=(2048 + 100, 2048, 2048))  # 0.2 g sideways, none on z: below 0.5 g
    for _ in range(6):
        lib.estimator_update(e, f, DT)
    assert e.acc_tilt_frames == 0
    # 0.5 g exactly, in float too (256/512 g, and sqrtf of a square is exact): not above it
    f = raw_frame(ffi, acc=(2048 + 256, 2048, 2048))
    lib.estimator_update(e, f, DT)
    assert e.acc_tilt_frames == 0
    f = raw_frame(ffi, acc=(2048 + 300, 2048, 2048))  # 0.59 g sideways: counted
    lib.estimator_update(e, f, DT)
    assert e.acc_tilt_frames == 1


# --- mixer -------------------------------------------------------------------------------------


def mix(fw, p, U):
    ffi, lib = fw
    F, back = ffi.new("float[4]"), ffi.new("float[4]", [math.nan] * 4)
    flags = lib.mixer_forces(p, ffi.new("float[4]", list(U)), F)
    lib.mixer_unmix(F, back)
    return flags, np.array(list(F)), np.array(list(back))


def allocation(F):
    """U = A F, from the definitions below eq. (11)."""
    F1, F2, F3, F4 = F
    return np.array([F1 + F2 + F3 + F4, F1 + F3 - F2 - F4, F3 + F4 - F1 - F2, F1 + F4 - F2 - F3])


@pytest.fixture
def band(fw):
    ffi, _ = fw
    return ffi.new(
        "mixer_params *",
        {"f_min": 0.5, "f_max": 2.0, "k2": 1e-5, "k1": 0.0, "pwm_min": 0, "pwm_max": 500},
    )


def test_unmix_is_the_papers_allocation(fw):
    ffi, lib = fw
    U = ffi.new("float[4]")
    for F in (
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
        [0.3, 1.1, 0.7, 2.0],
    ):
        lib.mixer_unmix(ffi.new("float[4]", F), U)
        np.testing.assert_allclose(list(U), allocation(F), atol=1e-6)


def test_a_non_zero_f_min_bounds_every_motor(fw, band):
    flags, F, back = mix(fw, band, [0.1, 0.0, 0.0, 0.0])  # asks for less than 4 f_min
    assert flags == 1 and np.allclose(F, 0.5)
    flags, F, back = mix(fw, band, [20.0, 0.0, 0.0, 0.0])  # more than 4 f_max
    assert flags == 1 and np.allclose(F, 2.0)
    flags, F, back = mix(fw, band, [5.0, 0.4, -0.3, 0.2])  # inside: exact
    assert flags == 0 and np.all(F >= 0.5) and np.all(F <= 2.0)
    np.testing.assert_allclose(allocation(F), [5.0, 0.4, -0.3, 0.2], atol=1e-6)


def test_a_command_spanning_exactly_the_room_is_not_scaled(fw, band):
    # roll 3.0: F1 = F3 = c + 0.75, F2 = F4 = c - 0.75, a span of 1.5 = f_max - f_min
    flags, F, back = mix(fw, band, [5.0, 3.0, 0.0, 0.0])
    assert flags == 0
    np.testing.assert_allclose(F, [2.0, 0.5, 2.0, 0.5], atol=1e-6)
    flags, F, back = mix(fw, band, [4.0, 3.0, 0.0, 0.0])  # collective moves, roll kept
    assert flags == 1
    np.testing.assert_allclose(F, [2.0, 0.5, 2.0, 0.5], atol=1e-6)


def test_more_than_the_room_scales_attitude_to_what_the_motors_can_do(fw, band):
    # the largest roll the motors can make: F1 = F3 = f_max, F2 = F4 = f_min: 2 (f_max - f_min)
    flags, F, back = mix(fw, band, [5.0, 4.0, 0.0, 0.0])
    assert flags == 2  # the collective 5/4 is the one that fits: unchanged
    np.testing.assert_allclose(F, [2.0, 0.5, 2.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(back, [5.0, 3.0, 0.0, 0.0], atol=1e-6)
    # a mixed command keeps its direction, reaching both limits
    U = np.array([2.0, 4.0, -2.0, 2.0])
    flags, F, back = mix(fw, band, U)
    assert flags == 3  # 0.5 per motor of collective does not fit either
    assert F.min() == pytest.approx(0.5, abs=1e-6) and F.max() == pytest.approx(2.0, abs=1e-6)
    np.testing.assert_allclose(F, [2.0, 0.5, 1.0, 0.5], atol=1e-6)  # A^T U / 4 halved, + 1.0
    np.testing.assert_allclose(
        back[1:] / np.linalg.norm(back[1:]), U[1:] / np.linalg.norm(U[1:]), atol=1e-6
    )


def test_pwm_with_a_floor_and_a_linear_curve(fw):
    ffi, lib = fw
    p = ffi.new("mixer_params *", {"k2": 0.0, "k1": 0.01, "pwm_min": 20, "pwm_max": 400})
    assert lib.mixer_pwm(p, 1.0) == 100  # F / k1
    assert lib.mixer_pwm(p, 1.004) == 100 and lib.mixer_pwm(p, 1.006) == 101  # nearest
    assert lib.mixer_pwm(p, 0.1) == 20 and lib.mixer_pwm(p, -3.0) == 20  # the floor
    assert lib.mixer_pwm(p, 3.995) == 400 and lib.mixer_pwm(p, 50.0) == 400  # the cap
    assert lib.mixer_pwm(p, math.nan) == 20
    assert lib.mixer_thrust(p, 250) == pytest.approx(2.5)
    q = ffi.new("mixer_params *", {"k2": 2e-5, "k1": 3e-3, "pwm_min": 0, "pwm_max": 511})
    # F = k2 pwm^2 + k1 pwm at pwm = 300: 1.8 + 0.9
    assert lib.mixer_thrust(q, 300) == pytest.approx(2.7, rel=1e-6)
    assert lib.mixer_pwm(q, 2.7) == 300


# --- failsafe ----------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [4, 8, 12])  # command, measurement, reference (run.c)
def test_a_non_finite_value_in_any_position_is_seen(fw, n):
    ffi, lib = fw
    v = ffi.new(f"double[{n + 1}]", [0.5] * n + [math.nan])  # one past the end: not read
    assert lib.failsafe_all_finite(v, n) == 1
    for i in range(n):
        for bad in (math.nan, math.inf, -math.inf):
            v[i] = bad
            assert lib.failsafe_all_finite(v, n) == 0, (i, bad)
            v[i] = -1e300
            assert lib.failsafe_all_finite(v, n) == 1


def test_sensor_faults_at_their_thresholds(fw):
    _, lib = fw
    assert lib.failsafe_sensor_faults(7, 0.0, 0.0, 0) == 0
    assert lib.failsafe_sensor_faults(8, 0.0, 0.0, 0) == STALE  # 8 ticks
    assert lib.failsafe_sensor_faults(9, 0.0, 0.0, 0) == STALE
    for phi, theta in ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (0.99, -0.99)):
        assert lib.failsafe_sensor_faults(0, phi, theta, 4) == 0  # 1.0 rad is allowed
    for phi, theta in ((1.001, 0.0), (-1.001, 0.0), (0.0, 1.001), (0.0, -1.001)):
        assert lib.failsafe_sensor_faults(0, phi, theta, 0) == TILT
    assert lib.failsafe_sensor_faults(0, 0.0, 0.0, 5) == TILT  # 5 frames
    assert lib.failsafe_sensor_faults(8, 2.0, 0.0, 5) == STALE | TILT


def test_faults_latch_until_a_fresh_arm_and_other_bits_do_not(fw):
    ffi, lib = fw
    s = ffi.new("failsafe *", {"armed": 7, "faults": 0xFFFFFFFF})
    lib.failsafe_init(s)
    assert (s.armed, s.faults) == (0, 0)
    assert lib.failsafe_arm(s) == 1 and lib.failsafe_check(s, 0) == 1
    assert s.armed == 1  # the --log "armed" column prints it: 0 or 1
    assert lib.failsafe_check(s, SATURATED | ARMED | 0xFFFF) == 1  # not faults
    assert s.faults == 0
    for fault in (STALE, NONFINITE, CONTROLLER, CUTOUT, TILT):
        assert lib.failsafe_check(s, fault) == 0
        assert lib.failsafe_arm(s) == 0 and lib.failsafe_check(s, 0) == 0  # repeated arm
        lib.failsafe_disarm(s)
        assert lib.failsafe_check(s, 0) == 0  # disarmed
        assert lib.failsafe_arm(s) == 1 and lib.failsafe_check(s, 0) == 1
    assert lib.failsafe_request(s, 0) == 0 and lib.failsafe_check(s, 0) == 0
    assert s.armed == 0
    assert lib.failsafe_request(s, 1) == 1 and s.armed == 1


# --- operator and flight sequence --------------------------------------------------------------


def _ops(fw, *reads, end=True):
    """The commands of one tick that reads each of `reads` in turn, then (end) no more."""
    ffi, lib = fw
    ops, p = ffi.new("op_commands *"), ffi.new("op_parser *")
    lib.op_clear(ops)
    lib.op_parser_init(p)
    for r in reads:
        lib.op_parse(p, r, len(r), ops)
    if end:
        lib.op_end_of_input(p, ops)
    return b"".join(ops.commands[0 : ops.count]), ops


def test_at_most_8_commands_a_tick_and_the_rest_reported(fw):
    cmds, ops = _ops(fw, b"a\nl\na\nl\na\nl\na\nl\n" + b"l\na\n")
    assert cmds == b"alalalal" and ops.ignored == 2 and ops.first_ignored == ord("l")


@pytest.mark.parametrize(
    "text, ignored",
    [
        (b"aaaaaaaad", 0),
        (b"a a a a a a a a a a d", 2),  # the 9th and 10th `a` found the list full
        (b"d", 0),
        (b"ad\n", 0),
        (b"a\nd", 0),
        (b"disarm\n", 0),
        (b"land\n", 0),
        (b"dx\n", 0),
    ],
)
def test_a_d_anywhere_disarms_and_is_never_dropped(fw, text, ignored):
    """README "Operator": a `d` byte disarms at once, whatever comes before it in the read; it
    is the last command of the tick, so nothing after the list's 8 places can drop it. A
    token holding a `d` is a disarm and nothing else: it is not counted as ignored."""
    cmds, ops = _ops(fw, text)
    assert cmds == b"d" and ops.ignored == ignored


@pytest.mark.parametrize(
    "text", [b"disarm\n", b"abort\n", b"land", b"la\n", b"aa\n", b"A\n", b"\ta\n", b"a\tx"]
)
def test_a_arms_only_as_a_whole_token(fw, text):
    cmds, _ = _ops(fw, text)
    assert b"a" not in cmds


def test_a_token_split_across_reads_is_one_token(fw):
    assert _ops(fw, b"a", b"b")[0] == b""  # "ab": nothing
    assert _ops(fw, b"a", end=False)[0] == b""  # not complete until no byte follows
    assert _ops(fw, b"a")[0] == b"a"  # `echo -n a`, then a quiet tick
    assert _ops(fw, b"l")[0] == b"l"
    cmds, ops = _ops(fw, b"xyz\n")
    assert cmds == b"" and ops.ignored == 1 and ops.first_ignored == ord("x")


def ref_of(fw):
    ffi, _ = fw
    return ffi.new("double[12]", [math.nan] * 12)


def test_climb_ramps_at_0_5_m_per_s_then_holds(fw):
    ffi, lib = fw
    fl = ffi.new("flight *")
    lib.flight_init(fl, 1.0, 0.01)
    lib.flight_start(fl, 0.2, 0.7)
    r = ref_of(fw)
    zs = []
    for k in range(1, 200):
        assert lib.flight_step(fl, 1, 0.5, r) == 0
        zs.append(r[0])
        assert r[3] == 0.7 and all(r[i] == 0.0 for i in (1, 2, 5, 6, 7, 8, 9, 10, 11))
        if r[0] < 1.0:
            assert r[0] == pytest.approx(0.2 + 0.5 * 0.01 * k) and r[4] == 0.5
        else:
            assert r[0] == 1.0 and r[4] == 0.0
    assert zs.index(1.0) in (159, 160)  # 0.8 m at 0.5 m/s: 1.6 s, 160 ticks
    lib.flight_start(fl, 1.5, -0.1)  # above the target: hold it
    lib.flight_step(fl, 1, 1.5, r)
    assert (r[0], r[3], r[4]) == (1.0, -0.1, 0.0)


def test_a_climb_that_reaches_the_target_exactly_holds_it_on_that_tick(fw):
    """README "Flight sequence": the climb ramps at 0.5 m/s up to the target, then holds it
    with a rate of 0. Steps of 2^-8 m (dt = 1/128 s) from 0.5 m reach 1.0 m exactly, in
    binary, on the 128th tick: that tick already holds."""
    ffi, lib = fw
    fl = ffi.new("flight *")
    lib.flight_init(fl, 1.0, 1.0 / 128)
    lib.flight_start(fl, 0.5, 0.0)
    r = ref_of(fw)
    for k in range(1, 128):
        lib.flight_step(fl, 1, 0.5, r)
        assert (r[0], r[4]) == (0.5 + k / 256, 0.5)
    lib.flight_step(fl, 1, 0.5, r)
    assert (r[0], r[4], fl.phase) == (1.0, 0.0, lib.FLIGHT_HOLD)


def test_landing_ramps_at_0_3_m_per_s_and_ends_after_400_ticks_at_the_floor(fw):
    ffi, lib = fw
    fl = ffi.new("flight *")
    lib.flight_init(fl, 1.0, 0.005)
    lib.flight_land(fl)  # idle: nothing to land
    assert fl.phase == 0
    lib.flight_start(fl, 1.0, 0.0)
    lib.flight_land(fl)
    r = ref_of(fw)
    prev, at_floor, ticks = 1.0, 0, 0
    while True:
        ticks += 1
        done = lib.flight_step(fl, 1, 0.5, r)  # the sonar never sees the ground
        if done:
            break
        assert r[0] >= -0.2 - 0.3 * 0.005  # at most one step past the floor
        if r[4] != 0.0:
            assert r[4] == -0.3 and r[0] == pytest.approx(prev - 0.3 * 0.005)
        else:
            assert r[0] == -0.2 and r[4] == 0.0
            at_floor += 1
        prev = r[0]
        assert ticks < 2000
    assert at_floor == 399  # the 400th tick at the floor disarms
    assert 1.2 / 0.0015 <= ticks - 400 <= 1.2 / 0.0015 + 2
    assert fl.phase == 0


def test_a_landing_ramp_that_reaches_the_floor_exactly_stops_there(fw):
    """README: the landing ramps the reference down at 0.3 m/s to -0.2 m and holds it there.
    From -0.173 m, 18 steps of 0.3 m/s * 5 ms reach -0.2 m exactly in double (checked here):
    the 19th tick is at the floor, with a rate of 0."""
    ffi, lib = fw
    step, z = 0.3 * 0.005, -0.173
    for _ in range(18):
        z -= step
    assert z == -0.2
    fl = ffi.new("flight *")
    lib.flight_init(fl, -0.173, 0.005)
    lib.flight_start(fl, -0.173, 0.0)
    r = ref_of(fw)
    lib.flight_step(fl, 1, 0.5, r)  # holds its target
    lib.flight_land(fl)
    for _ in range(18):
        lib.flight_step(fl, 1, 0.5, r)
        assert r[4] == -0.3
    assert r[0] == -0.2
    lib.flight_step(fl, 1, 0.5, r)
    assert (r[0], r[4], fl.floor_ticks) == (-0.2, 0.0, 1)


def test_landing_ends_after_40_ticks_on_the_ground(fw):
    ffi, lib = fw
    fl = ffi.new("flight *")
    lib.flight_init(fl, 1.0, 0.005)
    lib.flight_start(fl, 1.0, 0.0)
    lib.flight_land(fl)
    r = ref_of(fw)
    for _ in range(39):
        assert lib.flight_step(fl, 1, 0.05, r) == 0
    assert lib.flight_step(fl, 1, 0.12, r) == 0  # above 0.10 m: the count restarts
    for _ in range(39):
        assert lib.flight_step(fl, 1, 0.05, r) == 0
    assert lib.flight_step(fl, 1, 0.10, r) == 0  # at 0.10 m exactly: not below it, restarts
    assert lib.flight_step(fl, 0, 0.05, r) == 0  # no valid sonar: restarts too
    for _ in range(39):
        assert lib.flight_step(fl, 1, 0.0999, r) == 0
    assert lib.flight_step(fl, 1, 0.0999, r) == 1  # the 40th in a row
    assert fl.phase == 0


# --- motor board -------------------------------------------------------------------------------


def test_speed_packet_headers_other_than_001_are_refused(fw):
    ffi, lib = fw
    pwm = ffi.new("uint16_t[4]", [9, 9, 9, 9])
    for head in (0b000, 0b011, 0b101, 0b111):
        assert lib.mb_parse_speed_packet(bytes([head << 5, 0, 0, 0, 0]), pwm) == -1
    assert list(pwm) == [9, 9, 9, 9]
    bits = int("001" + "".join(format(v, "09b") for v in (511, 1, 256, 85)) + "0", 2)
    assert lib.mb_parse_speed_packet(bits.to_bytes(5, "big"), pwm) == 0
    assert list(pwm) == [511, 1, 256, 85]


def test_only_a_new_echo_within_range_corrects_the_height(fw):
    ffi, lib = fw
    e = calibrated(fw)  # no echo while calibrating
    assert not e.sonar_valid and e.z == 0.0
    for word in (
        880 + 2128,  # bit 15 clear: an old echo
        0x8000 | (880 + 5000),
    ):  # 2.35 m: beyond the sonar's range
        lib.estimator_update(e, raw_frame(ffi, ultrasound=word), DT)
        assert not e.sonar_valid and e.z == pytest.approx(0.0, abs=1e-6)
    lib.estimator_update(e, raw_frame(ffi, ultrasound=0x8000 | (880 + 426)), DT)  # 0.2 m
    assert e.sonar_valid and e.sonar_m == pytest.approx(426 * 0.00047, rel=1e-6)
    assert e.z == pytest.approx(GAIN_Z * 426 * 0.00047, rel=1e-3)  # the gain 0.1 on z
    assert e.dz == pytest.approx(GAIN_DZ * 426 * 0.00047, rel=1e-3)  # and 0.1 on dz


def test_a_reading_exactly_1_2_rad_from_body_z_is_not_more_than_1_2_rad(fw):
    """README: counted when MORE than 1.2 rad from body z. Raw x + 1016 and z - 117 counts
    from the level reading give, in float, an angle atan2(1016, 512 - 117) equal to 1.2f (found
    by evaluating the angle in float32 over every 12-bit pair); one count less on z is beyond."""
    ffi, lib = fw
    np32 = np.float32
    a = lambda c: (np32(c) / np32(512)) * np32(G)  # noqa: E731
    assert np32(np.arctan2(a(1016), a(-117) + np32(G))) == np32(1.2)
    for z, counted in ((2560 - 117, 0), (2560 - 118, 1)):
        e = calibrated(fw)
        lib.estimator_update(e, raw_frame(ffi, acc=(2048 + 1016, 2048, z)), DT)
        assert e.acc_tilt_frames == counted


def test_an_echo_exactly_0_25_m_from_the_estimate_is_within_the_gate(fw):
    """README "Innovation gate": only an echo FARTHER than 0.25 m corrects nothing. Level and
    at rest (no acceleration moves the estimate), the estimate set so that the innovation is
    0.25 m exactly in float: taken; one float step farther: gated."""
    ffi, lib = fw
    f32 = np.float32
    count = 2128
    h = f32(count) * f32(0.00047)  # nav_sonar_height, in float
    z_at = f32(h - f32(SONAR_GATE_M))
    assert f32(h - z_at) == f32(SONAR_GATE_M)  # exactly on the gate
    z_beyond = np.nextafter(z_at, f32(-1))
    assert f32(h - z_beyond) > f32(SONAR_GATE_M)
    for z0, taken in ((z_at, True), (z_beyond, False)):
        e = calibrated(fw)  # no echo yet
        e.z, e.dz = float(z0), 0.0
        lib.estimator_update(e, raw_frame(ffi, ultrasound=0x8000 | (880 + count)), DT)
        assert (e.sonar_valid, e.sonar_gated) == ((1, 0) if taken else (0, 1)), z0
        if taken:
            assert e.z == pytest.approx(z0 + GAIN_Z * SONAR_GATE_M, abs=1e-6)

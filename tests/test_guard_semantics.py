"""What a caller of the generated step can rely on, checked through fresh NaN-filled buffers (the
state before `initialize`, the command before every step) so that nothing passes by a lucky zero:
the held command is zero after `initialize` and is what a non-finite step returns; command limits
clamp every law, each command being the unlimited law's (CasADi's own evaluation of the law
without limits) clipped to its limits; status bits combine."""

import math

import numpy as np
import pytest

from asmcgen import laws
from asmcgen.sil import random_samples

from conftest import make_config, poisoned_controller

NONFINITE, TILT_FLOOR, SATURATED = 1, 2, 4
LAW_NAMES = ("asmc", "lqr", "adrc")
N_SAMPLES = 400


def _unlimited(law):
    """The law without command limits, as CasADi evaluates it: (y, ref, x) -> U (n, 4)."""
    program = laws.build(make_config(law=law, name=law))
    f, p = program.function(), program.parameter_values()

    def commands(y, ref, x):
        return np.asarray(f.map(len(y))(y.T, ref.T, x.T, p)[0]).T

    return program, commands


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    """law -> (limits (4, 2), unlimited commands function, program, poisoned C controller). The
    limits are the 25th and 75th percentiles of the unlimited commands on the random samples, so
    about half of them saturate in each channel, on either side."""
    cache = {}

    def get(law):
        if law not in cache:
            program, commands = _unlimited(law)
            y, ref, x = random_samples(N_SAMPLES, program.state_size(), seed=16)
            lo, hi = np.percentile(commands(y, ref, x), [25, 75], axis=0)
            cfg = make_config(
                law=law, name=law, **{"guards.u_min": lo.tolist(), "guards.u_max": hi.tolist()}
            )
            work = tmp_path_factory.mktemp(f"limited-{law}")
            cache[law] = (np.c_[lo, hi], commands, *poisoned_controller(cfg, work))
        return cache[law]

    return get


@pytest.mark.parametrize("law", LAW_NAMES)
def test_limits_clip_the_unlimited_law_and_say_so(limited, law):
    limits, commands, program, c = limited(law)
    y, ref, x = random_samples(N_SAMPLES, program.state_size(), seed=16)
    raw = commands(y, ref, x)
    expected = np.clip(raw, limits[:, 0], limits[:, 1])
    outside = (raw < limits[:, 0]) | (raw > limits[:, 1])
    assert outside.any(axis=1).sum() > N_SAMPLES // 2 and (~outside).all(axis=1).sum() > 0
    for k in range(N_SAMPLES):
        c.initialize()
        c.set_state(x[k])
        u = c.step(y[k], ref[k])
        np.testing.assert_allclose(u, expected[k], rtol=1e-12, atol=1e-12)
        assert np.array_equal(u[outside[k]], expected[k][outside[k]])  # exactly the limit
        assert bool(c.last_status & SATURATED) == bool(outside[k].any()), k


@pytest.mark.parametrize("law", LAW_NAMES)
def test_initialize_writes_the_whole_state_and_a_zero_held_command(limited, law):
    _, _, program, c = limited(law)
    c.initialize()  # into a fresh, NaN-filled state
    np.testing.assert_array_equal(c.state(), program.initial_state())
    y = np.zeros(8)
    y[2] = math.nan
    u = c.step(y, np.zeros(12))  # into a fresh, NaN-filled command
    assert c.last_status == NONFINITE
    np.testing.assert_array_equal(u, np.zeros(4))  # the held command of initialize: zero
    np.testing.assert_array_equal(c.state(), program.initial_state())


@pytest.mark.parametrize("law", LAW_NAMES)
def test_a_non_finite_input_anywhere_returns_the_last_valid_command(limited, law):
    _, _, program, c = limited(law)
    c.initialize()
    y = np.array([0.5, 0.05, -0.05, 0.1, 0.1, -0.1, 0.1, 0.0])
    ref = np.r_[1.0, 0.1, 0.1, 0.1, np.zeros(8)]
    c.step(y, ref)
    u1 = c.step(y, ref)  # a valid command that is not the first one
    x1 = c.state()
    assert np.all(np.isfinite(u1)) and u1.any()
    for where in range(8 + 12):
        for bad in (math.nan, math.inf, -math.inf):
            yy, rr = y.copy(), ref.copy()
            if where < 8:
                yy[where] = bad
            else:
                rr[where - 8] = bad
            u = c.step(yy, rr)
            assert c.last_status & NONFINITE, (where, bad)
            np.testing.assert_array_equal(u, u1, err_msg=f"input {where} = {bad}")
            np.testing.assert_array_equal(c.state(), x1)


# Finite inputs, of a finite sum, whose results overflow. ASMC: s1 ~ 1e300 and s1 * w1 in the
# adaptation. The baselines: z and dz of opposite signs near the largest double make the error
# and its rate overflow to infinities of opposite signs, and their weighted sum NaN (an infinity
# alone could be clipped back into the limits; in ASMC they would cancel in s1 = c1 e + de).
OVERFLOW = {"asmc": {4: 1e300}, "lqr": {0: 1.7e308, 4: -1.7e308}, "adrc": {0: 1.7e308, 4: -1.7e308}}


@pytest.mark.parametrize("law", LAW_NAMES)
def test_status_bits_combine_and_survive_an_overflow(limited, law):
    """Near phi = pi/2 the tilt floor acts and U1 = (...)/cos_floor leaves its limits: both bits
    at once. A result that then overflows adds NONFINITE without losing TILT_FLOOR, and returns
    the last valid command."""
    _, _, program, c = limited(law)
    c.initialize()
    y = np.zeros(8)
    y[1] = math.pi / 2 - 1e-9
    ref = np.r_[10.0, 0.1, 0.1, 0.1, np.zeros(8)]
    u1 = c.step(y, ref)
    assert c.last_status == TILT_FLOOR | SATURATED
    x1 = c.state()
    for where, value in OVERFLOW[law].items():
        y[where] = value
    u = c.step(y, ref)
    assert c.last_status & (NONFINITE | TILT_FLOOR) == NONFINITE | TILT_FLOOR, c.last_status
    np.testing.assert_array_equal(u, u1)
    np.testing.assert_array_equal(c.state(), x1)


def test_the_tilt_floor_flags_only_when_it_acts(tmp_path):
    """At |cos phi cos theta| equal to the floor the clamp changes nothing, so no TILT_FLOOR;
    just below it, it does. (theta = 0, so the tilt is cos(phi) itself, and C's cos is the same
    libm as Python's math.cos.)"""
    floor = math.cos(0.7)
    _, c = poisoned_controller(make_config(**{"guards.cos_floor": floor}), tmp_path)
    ref = np.r_[1.0, np.zeros(11)]
    for phi, flagged in ((0.7, False), (0.7 + 1e-9, True), (0.7 - 1e-9, False)):
        c.initialize()
        c.step(np.r_[0.0, phi, np.zeros(6)], ref)
        assert bool(c.last_status & TILT_FLOOR) == flagged, phi

"""The plant models against the paper's equations and physical invariants."""

import casadi as ca
import numpy as np
import pytest

from asmcgen.model import (
    ALLOCATION,
    paper_model,
    rigid_body_measurement,
    rigid_body_model,
    rk4_step,
    rotor_speeds,
)

from conftest import make_config
from paper_numpy import paper_plant_rhs


@pytest.fixture(scope="module")
def vehicle():
    return make_config().vehicle


def _vd(v):
    return {k: getattr(v, k) for k in ("m", "g", "L", "Jx", "Jy", "Jz", "kx", "ky", "kz", "f")}


def test_paper_model_is_eqs_9_and_15(vehicle):
    f = paper_model(vehicle)
    rng = np.random.default_rng(0)
    for _ in range(200):
        x, U, d = rng.normal(size=8), rng.normal(size=4) * 10, rng.normal(size=4)
        np.testing.assert_allclose(
            np.asarray(f(x, U, d)).ravel(),
            paper_plant_rhs(_vd(vehicle), x, U, d),
            rtol=1e-13,
            atol=1e-13,
        )


def test_hover_is_an_equilibrium_and_free_fall_falls(vehicle):
    for f, n, nd in ((paper_model(vehicle), 8, 4), (rigid_body_model(vehicle), 12, 6)):
        hover = np.asarray(f(np.zeros(n), [vehicle.m * vehicle.g, 0, 0, 0], np.zeros(nd))).ravel()
        assert np.abs(hover).max() < 1e-12
        fall = np.asarray(f(np.zeros(n), [0, 0, 0, 0], np.zeros(nd))).ravel()
        assert fall[1 if n == 8 else 5] == pytest.approx(-vehicle.g, rel=1e-15)


def test_allocation_inverse_and_rotor_speeds(vehicle):
    np.testing.assert_allclose(ALLOCATION @ (ALLOCATION.T / 4), np.eye(4), atol=1e-15)
    U = ca.DM([vehicle.m * vehicle.g, 0.1, -0.2, 0.3])
    om = np.asarray(ca.evalf(rotor_speeds(vehicle, U))).ravel()
    F = vehicle.kf * om**2
    np.testing.assert_allclose(ALLOCATION @ F, np.asarray(U).ravel(), rtol=1e-12)


def test_torque_free_rotation_conserves_energy_and_momentum(vehicle):
    """Eq. (13) with no rotor inertia, no input moment and no disturbance is Euler's equations:
    kinetic energy and |angular momentum| are invariants."""
    v = make_config(**{"vehicle.Jr": 0.0, "vehicle.Jy": 0.21}).vehicle  # three distinct inertias
    f = rigid_body_model(v)
    step = rk4_step(f, ca.Function("d", [ca.SX.sym("t")], [ca.DM.zeros(6)]), 1e-3)
    J = np.array([v.Jx, v.Jy, v.Jz])
    x = np.zeros(12)
    x[9:] = (0.5, -1.2, 0.8)
    U = [v.m * v.g, 0, 0, 0]
    e0, h0 = 0.5 * J @ x[9:] ** 2, np.linalg.norm(J * x[9:])
    for k in range(2000):
        x = np.asarray(step(x, U, k * 1e-3)).ravel()
    assert 0.5 * J @ x[9:] ** 2 == pytest.approx(e0, rel=1e-9)
    assert np.linalg.norm(J * x[9:]) == pytest.approx(h0, rel=1e-9)


def test_rigid_body_reduces_to_the_paper_model_at_small_angles(vehicle):
    """With Jr = 0 and small angles, eqs. (13)-(14) give eq. (15): the difference of the angular
    accelerations shrinks with the square of the attitude."""
    v = make_config(**{"vehicle.Jr": 0.0}).vehicle
    fr, fp = rigid_body_model(v), paper_model(v)
    rng = np.random.default_rng(1)
    errs = []
    for scale in (1e-2, 1e-3):
        ang, rates = rng.normal(size=3) * scale, rng.normal(size=3) * scale
        xr = np.r_[0, 0, 1, 0, 0, 0.2, ang, rates]
        U, d = [v.m * v.g, 0.3, -0.2, 0.1], np.zeros(6)
        y = np.asarray(ca.evalf(rigid_body_measurement(ca.DM(xr)))).ravel()
        xp = np.array([y[0], y[4], y[1], y[5], y[2], y[6], y[3], y[7]])
        ar = np.asarray(fr(xr, U, d)).ravel()
        ap = np.asarray(fp(xp, U, d[2:])).ravel()
        assert ar[5] == pytest.approx(ap[1], rel=1e-3)  # altitude: cos(phi)cos(theta) ~ 1
        errs.append(np.abs(ar[9:] - ap[[3, 5, 7]]).max())
    assert errs[1] < errs[0] / 50


def test_gyroscopic_term_has_the_sign_of_eq_13(vehicle):
    """A pitch rate with rotors 2, 3 faster than 1, 4 (Omega11 > 0) gives p' = -Jr q Omega11/Jx."""
    v = make_config(**{"vehicle.Jr": 1e-3}).vehicle
    f = rigid_body_model(v)
    U = ca.DM([v.m * v.g, 0, 0, -4.0])  # U4 < 0: F2 + F3 > F1 + F4
    x = np.zeros(12)
    x[10] = 0.5
    om = np.asarray(ca.evalf(rotor_speeds(v, U))).ravel()
    om11 = om[1] + om[2] - om[0] - om[3]
    assert om11 > 0
    pdot = float(f(x, U, np.zeros(6))[9])
    assert pdot == pytest.approx(-v.Jr * 0.5 * om11 / v.Jx, rel=1e-12)

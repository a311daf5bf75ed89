"""The design's linear algebra in plain floats (`asmcgen.laws.exactly`): the same results as
LAPACK's to rounding, and, unlike LAPACK's, the same bits whatever BLAS kernel the machine runs."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.linalg import expm, solve_discrete_are

from asmcgen import laws
from asmcgen.batch import cpu_flags
from asmcgen.config import shipped_config_path
from asmcgen.laws import exactly, hover, lqr

from conftest import ROOT


def _random_system(rng, n):
    a = rng.normal(size=(n, n))
    a *= 1.2 / max(abs(np.linalg.eigvals(a)))  # unstable, as a double integrator is at its edge
    b = rng.normal(size=(n, 1))
    q = np.diag(rng.uniform(0.1, 10.0, size=n))
    r = np.array([[rng.uniform(0.1, 10.0)]])
    return a, b, q, r


@pytest.mark.parametrize("seed", range(20))
def test_the_riccati_solution_is_scipys_and_satisfies_the_equation(seed):
    rng = np.random.default_rng(seed)
    a, b, q, r = _random_system(rng, 2 + seed % 2)
    p = np.array(exactly.solve_dare(a, b, q, r))
    np.testing.assert_allclose(p, solve_discrete_are(a, b, q, r), rtol=1e-9)
    residual = a.T @ p @ a - a.T @ p @ b @ np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a) + q - p
    assert np.abs(residual).max() <= 1e-9 * np.abs(p).max()
    k = np.array(exactly.lqr_gain(a, b, p, r))
    assert max(abs(np.linalg.eigvals(a - b @ k))) < 1  # the stabilizing solution


def test_the_shipped_lqr_gains_are_scipys_to_rounding():
    cfg = laws.load_config(shipped_config_path("lqr"))
    Ts = cfg.sample_time
    for i, (ch, g) in enumerate(zip(hover.channels(cfg.vehicle), lqr.design(cfg))):
        A, B = hover.zoh(ch, Ts)
        Q = np.diag([cfg.params.q_error[i], cfg.params.q_rate[i]]) * Ts
        R = np.array([[cfg.params.r[i] * ch.b**2 * Ts]])
        P = solve_discrete_are(A, B, Q, R)
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A).ravel()
        # the equation is ill-conditioned at Ts = 1 ms: LAPACK's own answers differ by 1e-13
        np.testing.assert_allclose([g.kp, g.kd], K, rtol=1e-11)


@pytest.mark.parametrize("scale", [1e-6, 1e-3, 0.3, 2.0])
def test_the_matrix_exponential_is_scipys(scale):
    rng = np.random.default_rng(7)
    for _ in range(10):
        m = scale * rng.normal(size=(3, 3))
        np.testing.assert_allclose(exactly.expm(m), expm(m), rtol=1e-12)


@pytest.mark.parametrize("a,b", [(0.0, 1e-3), (0.005, 0.43), (250.0, 3000.0), (1500.0, 1e5)])
def test_the_zero_order_hold_of_a_channel_is_scipys(a, b):
    """exp([A B; 0 0] Ts) of a damped double integrator at a 2 ms step, from a slow drag and a
    small moment arm to a fast drag and a light airframe (L/Jx of 3000 and beyond)."""
    ch, Ts = hover.Channel("z", "Altitude", a, b, 1 / b, a / b), 0.002
    A, B = hover.continuous(ch)
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2:] = A * Ts, B * Ts
    E = expm(M)
    Ad, Bd = hover.zoh(ch, Ts)
    np.testing.assert_allclose(Ad, E[:2, :2], rtol=1e-14, atol=1e-300)
    np.testing.assert_allclose(Bd, E[:2, 2:], rtol=1e-14, atol=1e-300)


def test_the_zero_order_hold_of_a_double_integrator_is_its_closed_form():
    """y'' = b u: Ad = [[1, T], [0, 1]], Bd = b [T^2 / 2, T] (no rounding in this case but
    the products')."""
    ch = hover.Channel("phi", "Roll", 0.0, 4.0, 0.25, 0.0)
    Ad, Bd = hover.zoh(ch, 0.5)
    assert Ad.tolist() == [[1.0, 0.5], [0.0, 1.0]]
    assert Bd.ravel().tolist() == [0.5, 2.0]


def test_singular_and_unsettled_problems_raise_arithmetic_errors():
    with pytest.raises(ZeroDivisionError):
        exactly.solve([[1.0, 2.0], [2.0, 4.0]], [[1.0], [0.0]])
    with pytest.raises(OverflowError):
        exactly.expm([[float("inf"), 0.0], [0.0, 0.0]])
    # an unstable mode that the input cannot reach: no stabilizing solution
    a, b = np.diag([2.0, 0.5]), np.array([[0.0], [1.0]])
    with pytest.raises(ArithmeticError):
        exactly.solve_dare(a, b, np.eye(2), np.eye(1))


_GAINS = (
    "import json; from asmcgen import laws; from asmcgen.laws import lqr; "
    "from asmcgen.config import shipped_config_path as p; "
    "print(json.dumps([[g.kp.hex(), g.kd.hex(), g.ki.hex()] for g in "
    "lqr.design(laws.load_config(p('lqr')))]))"
)


def test_the_lqr_gains_do_not_depend_on_the_blas_kernel():
    """The generated C prints these gains: OpenBLAS's kernels for older and newer x86 processors
    (which LAPACK's Riccati solver gives different last digits under) must give the same bits."""
    kernels = ["Prescott", "Nehalem"] + (["Haswell"] if "avx2" in cpu_flags() else [])
    if "sse2" not in cpu_flags():
        pytest.skip("OpenBLAS's x86 kernels need an x86 processor")
    seen = set()
    for kernel in kernels:
        env = {**os.environ, "OPENBLAS_CORETYPE": kernel, "PYTHONPATH": str(ROOT)}
        out = subprocess.run(
            [sys.executable, "-c", _GAINS], capture_output=True, text=True, env=env, timeout=120
        )
        assert out.returncode == 0, out.stderr
        seen.add(json.dumps(json.loads(out.stdout)))
    assert len(seen) == 1, seen


def test_the_one_norm_is_the_largest_column_sum():
    assert exactly._norm1([[1e-3, -2e-3], [-5e-4, 0.0]]) == 2e-3
    assert exactly._norm1([[0.0, 0.0], [0.0, 0.0]]) == 0.0


@pytest.mark.parametrize("norm", [0.0, 0.3, 0.5, 0.75, 1.0, 3.0, 1e3])
def test_the_exponential_scales_with_the_fewest_squarings(norm, monkeypatch):
    """Each squaring rounds again: the scaled matrix's norm is brought below 1/2 with the
    smallest power of two that does it, and squared back exactly that many times."""
    fewest = 0
    while norm / 2**fewest >= 0.5:
        fewest += 1
    squarings = []
    mul = exactly.mul
    monkeypatch.setattr(
        exactly, "mul", lambda a, b: (squarings.append(1) if a is b else None) or mul(a, b)
    )
    got = exactly.expm([[0.0, norm], [0.0, 0.0]])  # nilpotent: e^a = I + a, exactly
    assert got == [[1.0, norm], [0.0, 1.0]]
    assert len(squarings) == fewest

"""The small linear algebra of the linear baselines' design, the same to the last bit on every
machine: the matrix exponential of the zero-order hold and the discrete algebraic Riccati
equation of LQR.

Their results are printed into the generated C, which is committed and must regenerate
byte-identically anywhere. LAPACK and BLAS (numpy, scipy) do not promise that: the kernel they
run depends on the processor (fused multiply-adds, vector widths), and scipy's
`solve_discrete_are` gave LQR gains that differ from one machine to another in the 13th digit.
Here every result is computed with +, -, *, / on Python floats (IEEE doubles, never fused), in
a fixed order: a function of its inputs alone. The matrices are a channel's, 2 x 2 or 3 x 3, so
plain lists cost nothing.

Matrices are lists of rows; `np.ndarray` inputs are accepted and read as floats.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Matrix = list[list[float]]


def matrix(a) -> Matrix:
    return [[float(x) for x in row] for row in a]


def identity(n: int) -> Matrix:
    return [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]


def transpose(a: Matrix) -> Matrix:
    return [list(col) for col in zip(*a)]


def add(a: Matrix, b: Matrix) -> Matrix:
    return [[x + y for x, y in zip(ra, rb)] for ra, rb in zip(a, b)]


def scale(a: Matrix, s: float) -> Matrix:
    return [[x * s for x in row] for row in a]


def mul(a: Matrix, b: Matrix) -> Matrix:
    """a b, each element summed left to right (not `sum`, whose order changed in Python 3.12)."""
    cols = transpose(b)
    out = []
    for row in a:
        out_row = []
        for col in cols:
            acc = 0.0
            for x, y in zip(row, col):
                acc = acc + x * y
            out_row.append(acc)
        out.append(out_row)
    return out


def solve(a: Matrix, b: Matrix) -> Matrix:
    """x with a x = b: Gaussian elimination with partial pivoting (the first largest pivot).
    ZeroDivisionError for a singular `a`."""
    n = len(a)
    m = [list(ra) + list(rb) for ra, rb in zip(a, b)]
    for k in range(n):
        p = max(range(k, n), key=lambda i: abs(m[i][k]))
        if m[p][k] == 0.0:
            raise ZeroDivisionError("a singular matrix")
        m[k], m[p] = m[p], m[k]
        for i in range(k + 1, n):
            f = m[i][k] / m[k][k]
            m[i] = [x - f * y for x, y in zip(m[i], m[k])]
    x: dict[int, list[float]] = {}  # row k of the solution, found from the last row up
    for k in reversed(range(n)):
        row = []
        for j in range(len(m[0]) - n):
            acc = m[k][n + j]
            for i in range(k + 1, n):
                acc = acc - m[k][i] * x[i][j]
            row.append(acc / m[k][k])
        x[k] = row
    return [x[k] for k in range(n)]


def _norm1(a: Matrix) -> float:
    """The largest column sum of |a_ij|."""
    best = 0.0
    for col in transpose(a):
        acc = 0.0
        for x in col:
            acc = acc + abs(x)
        best = max(best, acc)
    return best


def expm(a: Matrix) -> Matrix:
    """e^a by scaling and squaring: a / 2^s has norm below 1/2 with the fewest squarings s,
    where the Taylor series is summed until a term no longer changes the sum (its terms fall
    at least twice as fast as a geometric series, so it ends); then s squarings."""
    n = len(a)
    norm = _norm1(a)
    if not math.isfinite(norm):
        raise OverflowError("a matrix exponential of a non-finite matrix")
    # 2^(e-1) <= norm < 2^e: norm / 2^(e+1) < 1/2, and no fewer squarings do it
    s = 0 if norm < 0.5 else math.frexp(norm)[1] + 1
    x = scale(a, math.ldexp(1.0, -s))
    out, term, k = identity(n), identity(n), 0
    while True:
        k += 1
        term = scale(mul(term, x), 1.0 / k)
        summed = add(out, term)
        if summed == out:
            break
        out = summed
    for _ in range(s):
        out = mul(out, out)
    return out


def solve_dare(a: Matrix, b: Matrix, q: Matrix, r: Matrix) -> Matrix:
    """The stabilizing solution P of P = A'PA - A'PB (R + B'PB)^-1 B'PA + Q, by the
    structure-preserving doubling algorithm (Chu, Fan and Lin 2005), which converges
    quadratically: with G = B R^-1 B', H = Q and W = I + G H,

        A <- A W^-1 A,  G <- G + A W^-1 G A',  H <- H + A' H W^-1 A,

    H tends to P, and A to 0 as the closed loop's 2^k-th power. It stops when a doubling no
    longer changes H, or after 100 doublings (2^100 steps of the Riccati recursion: a
    stabilizable channel settles in fewer than 40). ArithmeticError if it does not settle (no
    stabilizing solution: an unstabilizable channel or a zero weight)."""
    n = len(a)
    ak, hk = matrix(a), matrix(q)
    bm = matrix(b)
    gk = mul(bm, solve(matrix(r), transpose(bm)))
    # mutation: equivalent (constant): a stabilizable channel settles in under 40 doublings (the
    # shipped ones in 12 to 16); the cap only ends one that never settles, at 99, 100 or 101 alike
    for _ in range(100):
        w = add(identity(n), mul(gk, hk))
        w_a = solve(w, ak)  # W^-1 A
        w_g = solve(w, gk)  # W^-1 G
        at = transpose(ak)
        h_next = add(hk, mul(mul(at, hk), w_a))
        g_next = add(gk, mul(mul(ak, w_g), at))
        ak = mul(ak, w_a)
        if not all(math.isfinite(x) for row in h_next for x in row):
            raise ArithmeticError("the Riccati equation has no stabilizing solution")
        settled = h_next == hk
        hk, gk = h_next, g_next
        if settled:
            return [[(x + y) / 2 for x, y in zip(rx, ry)] for rx, ry in zip(hk, transpose(hk))]
    raise ArithmeticError("the Riccati equation did not settle in 100 doublings")


def lqr_gain(a: Matrix, b: Matrix, p: Matrix, r: Matrix) -> Matrix:
    """K = (R + B'PB)^-1 B'PA, the state feedback u = -K x of the cost whose DARE solution is P."""
    bt = transpose(matrix(b))
    bt_p = mul(bt, matrix(p))
    return solve(add(matrix(r), mul(bt_p, matrix(b))), mul(bt_p, matrix(a)))


def flatten(a: Sequence[Sequence[float]]) -> list[float]:
    return [x for row in a for x in row]

"""The SVD of a small task (a few rows, two or three columns) by one-sided Jacobi, compiled.

The control law takes one SVD per hop, of a task with one row per source and one column per
DOF. LAPACK's ``dgesdd`` (what ``np.linalg.svd`` calls, inside numba too) costs 2.5 us on a
3 x 3 task when its code is in the caches, and ~8 us in the service's loop, where every hop's
front-end evicts it: a workspace query, allocations, and a bidiagonalisation written for
large matrices. Hestenes' one-sided Jacobi method rotates pairs of columns until they are
orthogonal; with three columns it is a few hundred flops in a few dozen lines, and it is as
accurate (singular values to a few ulps of the largest, relative accuracy for the small ones
on well-scaled tasks: Demmel and Veselic, "Jacobi's method is more accurate than QR", 1992).
It rounds differently from LAPACK, at the 1e-16 level.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

MAX_SWEEPS = 40  # convergence is quadratic: a 3-column task takes 3-6 sweeps
_EPS = float(np.finfo(np.float64).eps)
# a column this small against the whole matrix (Frobenius) is a zero column's rounding noise:
# rotating it against the others would shrink it by ~eps a sweep and never pass the
# orthogonality test (a source at end-fire gives a zero row of J, two equal tracks two equal
# rows); singular values this small fall far below any rank tolerance
_NEGLIGIBLE = 2.0 * _EPS


@numba.njit(cache=True, nogil=True)
def _times_power_of_two(x: FloatArray, k: int) -> FloatArray:
    """x 2^k, exactly (in two factors: 2^k alone over- or underflows for |k| > 1022)."""
    half = k // 2
    return x * math.ldexp(1.0, half) * math.ldexp(1.0, k - half)


@numba.njit(cache=True, nogil=True)
def _rotate(q: FloatArray, i: int, j: int, c: float, s: float) -> None:
    """Columns i, j of q (p, r) <- (c q_i - s q_j, s q_i + c q_j), in place."""
    for k in range(q.shape[0]):
        x, y = q[k, i], q[k, j]
        q[k, i] = c * x - s * y
        q[k, j] = s * x + c * y


@numba.njit(cache=True, nogil=True)
def orthogonalise(q: FloatArray, w: FloatArray) -> int:
    """Rotate pairs of columns of q (p, r) until every pair is orthogonal to working
    precision, applying the same rotations to w (r, r). Returns the sweeps it took
    (MAX_SWEEPS + 1: it stopped without converging)."""
    p, r = q.shape
    negligible = _NEGLIGIBLE * _NEGLIGIBLE * np.sum(q * q)  # rotations keep the sum
    for sweep in range(MAX_SWEEPS):
        rotated = False
        for i in range(r - 1):
            for j in range(i + 1, r):
                alpha = beta = gamma = 0.0
                for k in range(p):
                    alpha += q[k, i] * q[k, i]
                    beta += q[k, j] * q[k, j]
                    gamma += q[k, i] * q[k, j]
                if alpha <= negligible or beta <= negligible:
                    continue  # a zero column, up to rounding
                if abs(gamma) <= _EPS * math.sqrt(alpha) * math.sqrt(beta):
                    continue  # orthogonal already
                rotated = True
                # the rotation that zeroes the pair's inner product (the smaller angle)
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.hypot(1.0, zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                _rotate(q, i, j, c, c * t)
                _rotate(w, i, j, c, c * t)
        if not rotated:
            return sweep + 1
    return MAX_SWEEPS + 1


@numba.njit(cache=True, nogil=True)
def jacobi_svd(b: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(Q (p, r), s (r,) descending, W (r, r)) with b = Q diag(s) W^T, for a finite b (p, r)
    with p >= r: Q's columns orthonormal (zero where s is zero), W orthogonal.

    b is scaled by a power of two that brings its largest entry into [0.5, 1): the squares
    and sums then neither overflow nor underflow for any finite b, and for entries in the
    usual range every operation gives the same digits as unscaled (scaling by 2^k is exact).
    """
    p, r = b.shape
    exponent = math.frexp(np.abs(b).max())[1] if b.size > 0 else 0
    q = _times_power_of_two(b, -exponent)
    w = np.eye(r)
    orthogonalise(q, w)
    norms = np.empty(r)
    for j in range(r):
        total = 0.0
        for k in range(p):
            total += q[k, j] * q[k, j]
        norms[j] = math.sqrt(total)
    order = np.argsort(-norms, kind="mergesort")  # ties keep their column order
    left, right = np.zeros((p, r)), np.empty((r, r))
    for new in range(r):
        old = order[new]
        right[:, new] = w[:, old]
        if norms[old] > 0.0:
            left[:, new] = q[:, old] / norms[old]
    return left, _times_power_of_two(norms[order], exponent), right

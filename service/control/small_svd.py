"""The SVD of a small task (a few rows, two or three columns) by one-sided Jacobi, and the
pseudo-inverse with its report, compiled.

The control law takes one SVD per hop, of a task with one row per source and one column per
DOF. LAPACK's ``dgesdd`` (what ``np.linalg.svd`` calls, inside numba too) costs 2.5 us on a
3 x 3 task when its code is in the caches, and ~8 us in the service's loop, where every hop's
front-end evicts it: a workspace query, allocations, and a bidiagonalisation written for
large matrices. Hestenes' one-sided Jacobi method rotates pairs of columns until they are
orthogonal; with three columns it is a few hundred flops in a few dozen lines, and it is as
accurate (singular values to a few ulps of the largest, relative accuracy for the small ones
on well-scaled tasks: Demmel and Veselic, "Jacobi's method is more accurate than QR", 1992).
Written as scalar loops: numba compiles them in a fraction of the time numpy calls take.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

MAX_SWEEPS = 40  # convergence is quadratic: a 3-column task takes 3-6 sweeps
MAX_CONDITION_NUMBER = 1e16  # reported instead of inf so that the status stays finite
_EPS = float(np.finfo(np.float64).eps)
# a column this small against the whole matrix (Frobenius) is a zero column's rounding noise:
# rotating it against the others would shrink it by ~eps a sweep and never pass the
# orthogonality test (a source at end-fire gives a zero row of J, two equal tracks two equal
# rows); singular values this small fall far below any rank tolerance
_NEGLIGIBLE = 2.0 * _EPS


@numba.njit(cache=True, nogil=True)
def orthogonalise(q: FloatArray, w: FloatArray) -> int:
    """Rotate pairs of columns of q (p, r) until every pair is orthogonal to working
    precision, applying the same rotations to w (r, r). Returns the sweeps it took
    (MAX_SWEEPS + 1: it stopped without converging)."""
    p, r = q.shape
    total = 0.0
    for k in range(p):
        for j in range(r):
            total += q[k, j] * q[k, j]
    negligible = _NEGLIGIBLE * _NEGLIGIBLE * total  # rotations keep the sum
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
                s = c * t
                for m in (q, w):  # columns i, j <- (c m_i - s m_j, s m_i + c m_j)
                    for k in range(m.shape[0]):
                        x, y = m[k, i], m[k, j]
                        m[k, i] = c * x - s * y
                        m[k, j] = s * x + c * y
        if not rotated:
            return sweep + 1
    return MAX_SWEEPS + 1


@numba.njit(cache=True, nogil=True)
def jacobi_svd(b: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(Q (p, r), s (r,) descending, W (r, r)) with b = Q diag(s) W^T, for a finite b (p, r)
    with p >= r: Q's columns orthonormal (zero where s is zero), W orthogonal.

    b is scaled by a power of two that brings its largest entry into [0.5, 1): the squares
    and sums then neither overflow nor underflow for any finite b (scaling by 2^k is exact;
    2^k alone over- or underflows for |k| > 1022).
    """
    p, r = b.shape
    largest = 0.0
    for k in range(p):
        for j in range(r):
            largest = max(largest, abs(b[k, j]))
    exponent = math.frexp(largest)[1]
    half, rest = exponent // 2, exponent - exponent // 2  # 2^k in two factors, applied in turn
    q = np.empty((p, r))
    w = np.zeros((r, r))
    for j in range(r):
        w[j, j] = 1.0
        for k in range(p):
            q[k, j] = b[k, j] * math.ldexp(1.0, -half) * math.ldexp(1.0, -rest)
    orthogonalise(q, w)
    norms = np.empty(r)
    order = np.empty(r, dtype=np.int64)
    for j in range(r):
        total = 0.0
        for k in range(p):
            total += q[k, j] * q[k, j]
        norms[j] = math.sqrt(total)
        # insertion by descending norm; ties keep their column order
        at = j
        while at > 0 and norms[order[at - 1]] < norms[j]:
            order[at] = order[at - 1]
            at -= 1
        order[at] = j
    left, s, right = np.zeros((p, r)), np.empty(r), np.empty((r, r))
    for new in range(r):
        old = order[new]
        s[new] = norms[old] * math.ldexp(1.0, half) * math.ldexp(1.0, rest)
        for k in range(r):
            right[k, new] = w[k, old]
        if norms[old] > 0.0:
            for k in range(p):
                left[k, new] = q[k, old] / norms[old]
    return left, s, right


@numba.njit(cache=True, nogil=True)
def svd_pseudo_inverse(
    task: FloatArray, rank_tolerance: float, damping: float
) -> tuple[FloatArray, FloatArray, int, bool, float]:
    """(J^+ (m, k), singular values (r,) descending, r = min(k, m), rank, damped, condition
    number) of a finite task J (k, m), through its SVD (``jacobi_svd``).

    Singular values below rank_tolerance x the largest count as zero; when the smallest is
    below ``damping``, every one is inverted as s / (s^2 + damping^2) (damped least squares).
    The condition number is largest / smallest, capped at MAX_CONDITION_NUMBER.
    """
    k, m = task.shape
    tall = k >= m
    left, s, right = jacobi_svd(task if tall else task.T.copy())
    r = s.size
    inverse = np.zeros(r)
    rank, damped, condition = 0, False, MAX_CONDITION_NUMBER
    if r > 0:
        threshold = rank_tolerance * s[0]
        damped = s[r - 1] < damping
        if s[r - 1] > 0.0:
            condition = min(s[0] / s[r - 1], MAX_CONDITION_NUMBER)
        for i in range(r):
            if s[i] > threshold:
                rank += 1
            if damped:
                inverse[i] = s[i] / (s[i] * s[i] + damping * damping)
            else:
                inverse[i] = 1.0 / s[i] if s[i] > threshold else 0.0
    # J = Q S W^T when tall, W S Q^T otherwise: J^+ = W S^+ Q^T, or Q S^+ W^T
    rows, cols = (right, left) if tall else (left, right)
    out = np.zeros((m, k))
    for i in range(m):
        for j in range(k):
            for t in range(r):
                out[i, j] += rows[i, t] * inverse[t] * cols[j, t]
    return out, s, rank, damped, condition

"""The control law's arithmetic for one hop, compiled with numba.

A task has a few rows (one per source) and two or three columns (the DOF): numpy's SVD and the
handful of array operations around it cost ~20 us per hop to dispatch, for a computation of a
few hundred flops. One compiled call does the rest of the law once J_hat is known: scaling,
weights, the SVD (``small_svd``: one-sided Jacobi, not LAPACK) and the inversion, the gain,
the saturation and the DOF mapping. J^+ is assembled from the SVD with loops; after it the
operations are numpy's, one for one and in the same order (elementwise IEEE arithmetic, BLAS
products). The checked Python path and the compiled servo step both call these kernels, so
they compute the same command to the bit.
``warm_up()`` compiles them (or loads them from the cache) before a real-time loop starts.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from service.control.small_svd import jacobi_svd

FloatArray = npt.NDArray[np.float64]

MAX_CONDITION_NUMBER = 1e16  # reported instead of inf so that the status stays finite
OK, ZERO_TASK, NON_FINITE = 0, 1, 2  # status of ``weighted_command``
CONSTANT, ADAPTIVE = 0, 1  # gain kinds of ``weighted_command``


@numba.njit(cache=True, nogil=True)
def svd_pseudo_inverse(
    task: FloatArray, rank_tolerance: float, damping: float
) -> tuple[FloatArray, FloatArray, int, bool]:
    """(J^+ (m, k), singular values (r,) descending, r = min(k, m), rank, damped) of a finite
    task J (k, m), through its SVD (``small_svd.jacobi_svd``).

    Singular values below rank_tolerance x the largest count as zero; when the smallest is
    below ``damping``, every one is inverted as s / (s^2 + damping^2) (damped least squares).
    Raises ``LinAlgError`` on a non-finite task, as ``np.linalg.svd`` does.
    """
    if not np.isfinite(task).all():
        raise np.linalg.LinAlgError("Array must not contain infs or NaNs.")
    k, m = task.shape
    tall = k >= m
    left, s, right = jacobi_svd(task if tall else task.T.copy())
    r = s.size
    inverse = np.zeros(r)
    rank, damped = 0, False
    if r > 0:
        threshold = rank_tolerance * s[0]
        damped = s[r - 1] < damping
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
    return out, s, rank, damped


@numba.njit(cache=True, nogil=True)
def condition_number(s: FloatArray) -> float:
    """largest / smallest of singular values (r,) descending (largest > 0), capped."""
    smallest = s[s.size - 1]
    if smallest > 0:
        return min(s[0] / smallest, MAX_CONDITION_NUMBER)
    return MAX_CONDITION_NUMBER


@numba.njit(cache=True, nogil=True)
def tau_rows(t: FloatArray, dist: FloatArray, max_tau: float, max_tau_sq: float) -> FloatArray:
    """J_tau (n, 3) (eq. 16) for tau (n,) [s] in [-A, A], distances (n,) [m], A and A^2."""
    out = np.empty((t.size, 3))
    for i in range(t.size):
        root = max_tau_sq - t[i] * t[i]
        if root < 0.0:
            root = 0.0
        root = np.sqrt(root)
        scale = max_tau * dist[i]
        out[i, 0] = -(root * root) / scale
        out[i, 1] = t[i] * root / scale
        out[i, 2] = root
    return out


@numba.njit(cache=True, nogil=True)
def adaptive_gain(x: float, at_zero: float, at_infinity: float, slope_at_zero: float) -> float:
    """lambda(x) = (l0 - linf) exp(-l0' x / (l0 - linf)) + linf [1/s] (``gain.AdaptiveGain``)."""
    span = at_zero - at_infinity
    return span * math.exp(-slope_at_zero * x / span) + at_infinity


@numba.njit(cache=True, nogil=True)
def saturated(q: FloatArray, limits: FloatArray) -> tuple[FloatArray, bool]:
    """q scaled as a whole so that every |q_i| <= limits_i (``law.saturate``)."""
    ratio = 0.0
    for i in range(q.size):
        r = abs(q[i]) / limits[i]
        if i == 0 or r > ratio:
            ratio = r
    if ratio <= 1.0:
        return q, False
    return q / ratio, True


@numba.njit(cache=True, nogil=True)
def weighted_command(
    jhat: FloatArray,
    error: FloatArray,
    scale: float,
    dof: FloatArray,
    all_dof: bool,
    weights: FloatArray,
    drop_unweighted: bool,
    rank_tolerance: float,
    damping: float,
    gain: tuple[int, float, float, float],
    limits: FloatArray,
) -> tuple[FloatArray, FloatArray, int, bool, float, bool, float, float, int]:
    """u = -lambda (W^1/2 J_hat G / A)^+ W^1/2 e / A, saturated, for J_hat (n, 3) [s per unit
    of u], e (n,) [s], scale = 1 / A [1/s], the DOF map G (3, m) (identity when ``all_dof``),
    weights (n,) in [0, 1] (rows of weight 0 dropped when ``drop_unweighted``), the gain as
    (kind, value or at_zero, at_infinity, slope_at_zero) and the limits (m,) of q.

    Returns (u (3,), singular values, rank, damped, condition number, saturated, gain [1/s],
    ||e|| [s], status): ``ZERO_TASK`` when the task is zero, ``NON_FINITE`` when u is not finite.
    """
    task = jhat * scale
    if not all_dof:
        task = task @ dof
    root_w = np.sqrt(weights)
    scaled_error = error * scale
    weighted = root_w * error * scale
    for i in range(task.shape[0]):
        for j in range(task.shape[1]):
            task[i, j] = root_w[i] * task[i, j]
    if drop_unweighted and root_w.min() == 0.0:
        used = root_w > 0.0
        task, scaled_error, weighted = task[used], scaled_error[used], weighted[used]
    inverse, s, rank, damped = svd_pseudo_inverse(task, rank_tolerance, damping)
    if s.size == 0 or s[0] <= 0.0:
        return np.zeros(3), s, rank, damped, 0.0, False, 0.0, 0.0, ZERO_TASK
    normalised_error = math.sqrt(np.dot(scaled_error, scaled_error))
    kind, value, at_infinity, slope = gain
    lam = value if kind == CONSTANT else adaptive_gain(normalised_error, value, at_infinity, slope)
    q, clipped = saturated(-lam * inverse @ weighted, limits)
    u = q if all_dof else dof @ q
    status = OK if np.isfinite(u).all() else NON_FINITE
    error_norm = math.sqrt(np.dot(error, error))
    return u, s, rank, damped, condition_number(s), clipped, lam, error_norm, status


def warm_up() -> None:
    """Compile (or load from the cache) the kernels, for the types a hop gives them."""
    for columns in (3, 2):
        svd_pseudo_inverse(np.eye(3)[:, :columns].copy(), 1e-6, 0.0)
    t, dist = np.array([1e-4, -2e-4, 3e-4]), np.ones(3)
    frozen = t.copy()
    frozen.setflags(write=False)  # a TdoaFeatures' tau is read-only
    kept_dist = dist.copy()
    kept_dist.setflags(write=False)
    for tau in (t, frozen):
        for ell in (dist, kept_dist):
            tau_rows(tau, ell, 6e-4, 3.6e-7)
    jhat = tau_rows(t, dist, 6e-4, 3.6e-7)
    kept = jhat.copy()
    kept.setflags(write=False)  # J_hat as the features keep it
    for matrix in (jhat, kept):
        for dof in (np.eye(3), np.eye(3)[:, :2].copy()):
            weighted_command(matrix, t, 1.0 / 6e-4, dof, dof.shape[1] == 3, np.ones(3), True,
                             1e-6, 0.02, (ADAPTIVE, 2.0, 0.4, 4.0), np.ones(dof.shape[1]))

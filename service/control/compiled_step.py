"""One servo hop in one compiled call: features, J_hat, the law, the motion prior, the twist.

``compiled.weighted_command`` made the law's arithmetic one call; around it, the servo stage
still made a dozen small Python and numpy calls per hop (validation, J_hat, tau_dot = J_tau u,
the mounting transform), several times the cost of the arithmetic. ``servo_step`` does them
all, with the operations of the Python path in the same order (elementwise IEEE arithmetic,
the same BLAS calls and SVD), so that its results are bit for bit the Python path's.

Passing arguments to a compiled function costs ~0.2 us per array and returning an array more
(numba unpickles its type each time): the constants of a task travel as one float64 vector
(``pack_task``), a hop's inputs as another, and the outputs are written into a buffer the
caller allocates. ``warm_up()`` compiles the kernel (or loads it from the cache).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from service.control.compiled import ADAPTIVE, OK, FloatArray, tau_rows, weighted_command

REFUSED = 3  # status: an input that the checked Python path must judge (it says why)
# the strategy codes of ``interaction.InteractionStrategy``
STRATEGY_CURRENT, STRATEGY_DESIRED_DISTANCE, STRATEGY_DESIRED, STRATEGY_MEAN = 0, 1, 2, 3
# indices of the task vector's header; after it: tau* (n) [s], ell* (n) [m], L(s*, ell*)
# (n x 3, row-major), the limits of q (m), the DOF map G (3 x m, row-major)
(MAX_TAU, MAX_TAU_SQ, TAU_LIMIT, RANK_TOLERANCE, DAMPING, GAIN_KIND, GAIN_VALUE,
 GAIN_AT_INFINITY, GAIN_SLOPE, COS_YAW, SIN_YAW, OFFSET_X, OFFSET_Y, N_DOF, HEADER) = range(15)


def pack_task(
    header: dict[int, float],
    tau_star: FloatArray,
    ell_star: FloatArray,
    desired_matrix: FloatArray,
    limits: FloatArray,
    dof: FloatArray,
) -> FloatArray:
    """The task vector of ``servo_step``: ``header`` maps every index below HEADER to its value
    (the gain kind as 0 or 1, N_DOF = m); tau* and ell* (n,), L(s*, ell*) (n, 3), limits (m,),
    G (3, m)."""
    if sorted(header) != list(range(HEADER)):
        raise ValueError(f"the task header needs the {HEADER} values, got {sorted(header)}")
    parts = ([header[i] for i in range(HEADER)], tau_star, ell_star, np.ravel(desired_matrix),
             limits, np.ravel(dof))
    return np.concatenate([np.asarray(p, dtype=np.float64) for p in parts])


def output_size(n: int) -> int:
    """Length of ``servo_step``'s output buffer: u (3,), e (n,), tau_rate (n,), singular
    values (up to 3)."""
    return 3 + 2 * n + 3


@numba.njit(cache=True, nogil=True)
def _clamped(v: float, bound: float) -> float:
    """min(max(v, -bound), bound) as Python's builtins compute it (NaN stays NaN)."""
    if -bound > v:
        v = -bound
    if bound < v:
        v = bound
    return v


@numba.njit(cache=True, nogil=True)
def feature_taus(
    taus: FloatArray, weights: FloatArray, max_tau: float, limit: float
) -> tuple[FloatArray, bool]:
    """(tau (n,) [s] as ``TdoaFeatures.measured`` keeps it, whether every value is accepted):
    an untrusted track's (weight 0) clamped to [-A, A] first (``servo.untrusted_clamped``);
    NaN, Inf and |tau| > limit = A (1 + tolerance) are refused (GeometryError in Python)."""
    out = np.empty(taus.size)
    for i in range(taus.size):
        v = taus[i]
        if weights[i] == 0.0:
            v = _clamped(v, max_tau)
        if not abs(v) <= limit:
            return out, False
        out[i] = _clamped(v, max_tau)
    return out, True


@numba.njit(cache=True, nogil=True)
def _valid_inputs(weights: FloatArray, distance: FloatArray) -> bool:
    """What ``ServoLaw._weights`` and ``features._distances`` accept: weights in [0, 1], one
    of them > 0, distances in (0, inf) (NaN fails every comparison)."""
    weighted = False
    for i in range(weights.size):
        if not 0.0 <= weights[i] <= 1.0:
            return False
        weighted = weighted or weights[i] > 0.0
    for i in range(distance.size):
        if not 0.0 < distance[i] < math.inf:
            return False
    return weighted


@numba.njit(cache=True, nogil=True)
def _task_parts(
    task: FloatArray, n: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """(tau*, ell*, L(s*, ell*), limits, G) of a task vector for n sources. The matrices are
    copies: BLAS then gets operands laid out as the Python path's own arrays."""
    m = int(task[N_DOF])
    start = HEADER
    tau_star, ell_star = task[start:start + n], task[start + n:start + 2 * n]
    start += 2 * n
    desired = task[start:start + 3 * n].copy().reshape(n, 3)
    start += 3 * n
    limits = task[start:start + m].copy()
    dof = task[start + m:start + 4 * m].copy().reshape(3, m)
    return tau_star, ell_star, desired, limits, dof


@numba.njit(cache=True, nogil=True)
def _interaction(
    tau: FloatArray, distance: FloatArray, ell_star: FloatArray, desired: FloatArray,
    strategy: int, max_tau: float, max_tau_sq: float,
) -> tuple[FloatArray, FloatArray]:
    """(J_hat (n, 3) of the strategy, J_tau (n, 3) at ``distance`` for the motion prior), as
    ``InteractionModel.matrix`` and ``TdoaFeatures.interaction`` compute them."""
    current = tau_rows(tau, distance, max_tau, max_tau_sq)
    if strategy == STRATEGY_CURRENT:
        return current, current
    if strategy == STRATEGY_DESIRED_DISTANCE:
        return tau_rows(tau, ell_star, max_tau, max_tau_sq), current
    if strategy == STRATEGY_DESIRED:
        return desired, current
    return 0.5 * (current + desired), current


@numba.njit(cache=True, nogil=True)
def _twist(u: FloatArray, task: FloatArray, unicycle: bool) -> tuple[float, float, float]:
    """``Mounting.mic_to_base`` term for term; linear_y = 0 on a unicycle."""
    c, s, offset_x, offset_y = task[COS_YAW], task[SIN_YAW], task[OFFSET_X], task[OFFSET_Y]
    vx, vy, w = u[0], u[1], u[2]
    linear_x = c * vx - s * vy + w * offset_y
    linear_y = 0.0 if unicycle else s * vx + c * vy - w * offset_x
    return linear_x, linear_y, w


@numba.njit(cache=True, nogil=True)
def servo_step(
    hop: FloatArray, task: FloatArray, strategy: int, all_dof: bool, unicycle: bool,
    out: FloatArray,
) -> tuple[int, int, int, bool, float, bool, float, float, float, float, float]:
    """One hop: hop = (tau (n) [s], weights (n) (confidences, 0 = untrusted), ell (n) [m]);
    ``task`` from ``pack_task``; strategy = ``STRATEGY_*``; all_dof: G is the identity.

    Writes u (3,), e (n,), tau_rate (n,) [s/s] and the singular values into ``out``
    (``output_size``); returns (status, rank, number of singular values, damped, condition,
    saturated, gain [1/s], ||e|| [s], twist linear_x, linear_y, angular_z). ``REFUSED``,
    ``ZERO_TASK`` or ``NON_FINITE``: the Python path must judge (it raises or holds).
    """
    n = hop.size // 3
    weights, distance = hop[n:2 * n], hop[2 * n:]
    max_tau = task[MAX_TAU]
    tau, accepted = feature_taus(hop[:n], weights, max_tau, task[TAU_LIMIT])
    if not (accepted and _valid_inputs(weights, distance)):
        return REFUSED, 0, 0, False, 0.0, False, 0.0, 0.0, 0.0, 0.0, 0.0
    tau_star, ell_star, desired, limits, dof = _task_parts(task, n)
    error = tau - tau_star
    jhat, current = _interaction(tau, distance, ell_star, desired, strategy, max_tau,
                                 task[MAX_TAU_SQ])
    gain = (int(task[GAIN_KIND]), task[GAIN_VALUE], task[GAIN_AT_INFINITY], task[GAIN_SLOPE])
    u, s, rank, damped, condition, clipped, lam, error_norm, status = weighted_command(
        jhat, error, 1.0 / max_tau, dof, all_dof, weights, True, task[RANK_TOLERANCE],
        task[DAMPING], gain, limits,
    )
    if status != OK:
        return status, rank, 0, damped, condition, clipped, lam, error_norm, 0.0, 0.0, 0.0
    linear_x, linear_y, angular_z = _twist(u, task, unicycle)
    if not (math.isfinite(linear_x) and math.isfinite(linear_y) and math.isfinite(angular_z)):
        status = REFUSED  # Twist2D.is_finite: the stage holds on it
    out[:3] = u
    out[3:3 + n] = error
    out[3 + n:3 + 2 * n] = _motion_prior(current, u)  # predicted_tau_rate: J_tau u
    out[3 + 2 * n:3 + 2 * n + s.size] = s
    return (status, rank, s.size, damped, condition, clipped, lam, error_norm, linear_x,
            linear_y, angular_z)


@numba.njit(cache=True, nogil=True)
def _motion_prior(current: FloatArray, u: FloatArray) -> FloatArray:
    """J_tau u (n,) [s/s] rounded as numpy's ``J_tau @ u`` is: a BLAS gemv, except for one row,
    which numpy's matmul takes as a dot product (a gemv rounds it differently, 1 ulp)."""
    if current.shape[0] == 1:
        return np.array([np.dot(current[0], u)])
    return current @ u


def warm_up() -> None:
    """Compile (or load from the cache) ``servo_step`` for the types ``step.ServoStep`` gives."""
    tau = np.array([1e-4, -2e-4, 3e-4])
    hop = np.concatenate((tau, np.ones(3), np.ones(3)))
    for m in (3, 2):
        header = {i: 0.0 for i in range(HEADER)}
        header.update({MAX_TAU: 6e-4, MAX_TAU_SQ: 3.6e-7, TAU_LIMIT: 6.3e-4, RANK_TOLERANCE: 1e-6,
                       GAIN_KIND: float(ADAPTIVE), GAIN_VALUE: 2.0, GAIN_AT_INFINITY: 0.4,
                       GAIN_SLOPE: 4.0, COS_YAW: 1.0, N_DOF: float(m)})
        task = pack_task(header, tau, np.ones(3), np.ones((3, 3)), np.ones(m), np.eye(3)[:, :m])
        servo_step(hop, task, STRATEGY_CURRENT, m == 3, m == 2, np.empty(output_size(3)))

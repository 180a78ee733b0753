"""The control law's per-hop maths, compiled with numba: its one implementation.

measured tau -> features (clamped to [-A, A], inputs checked) -> J_hat of the interaction
strategy -> the weighted task's pseudo-inverse with its report (``small_svd``) -> the gain ->
saturation keeping direction -> the DOF map G and the base-frame twist -> the motion prior
tau_dot = J_tau u. ``law_hop`` does all of it in one call, for the servo stage, replay,
the simulations and the experiments alike; the Python objects (``TdoaFeatures``,
``InteractionModel``, ``ServoLaw``) call it or its pieces and only check shapes and types.

Passing arguments to a compiled function costs ~0.2 us per array and returning an array more:
a task's constants travel as one float64 vector (``pack_task``), a hop's inputs as another,
and the outputs go into a buffer that the caller allocates (``output_size``). Every array
argument is a writable C-contiguous float64 array: one type, one specialisation to compile.
Scalar loops rather than numpy calls: numba compiles them several times faster.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from service.control.small_svd import svd_pseudo_inverse
from service.kinematics import base_twist

FloatArray = npt.NDArray[np.float64]

# status of a step: OK, or why there is no command (the law raises with its own message)
(OK, TAU_NOT_FINITE, TAU_BEYOND_END_FIRE, BAD_WEIGHTS, NO_WEIGHT, BAD_DISTANCE, ZERO_TASK,
 NON_FINITE) = range(8)
CURRENT, DESIRED_DISTANCE, DESIRED, MEAN = range(4)  # InteractionStrategy, in its order
CONSTANT, ADAPTIVE = 0, 1  # gain kinds
# the task vector's header, by index; after it: tau* (n) [s], ell* (n) [m], L(s*, ell*)
# (n x 3, row-major), the limits of q (m), the DOF map G (3 x m, row-major)
HEADER_FIELDS = ("max_tau", "tau_limit", "rank_tolerance", "damping", "gain_kind", "gain_value",
                 "gain_at_infinity", "gain_slope", "strategy", "unicycle", "cos_yaw", "sin_yaw",
                 "offset_x", "offset_y", "n_dof")
(MAX_TAU, TAU_LIMIT, RANK_TOLERANCE, DAMPING, GAIN_KIND, GAIN_VALUE, GAIN_AT_INFINITY,
 GAIN_SLOPE, STRATEGY, UNICYCLE, COS_YAW, SIN_YAW, OFFSET_X, OFFSET_Y, N_DOF) = range(15)
HEADER = len(HEADER_FIELDS)


def pack_task(
    tau_star: FloatArray, ell_star: FloatArray, desired: FloatArray, limits: FloatArray,
    dof: FloatArray, **header: float,
) -> FloatArray:
    """The task vector of ``law_hop``: tau* and ell* (n,), L(s*, ell*) (n, 3), the
    limits (m,) of q, G (3, m), and every field of HEADER_FIELDS by name (codes as floats)."""
    if sorted(header) != sorted(HEADER_FIELDS):
        raise ValueError(f"a task needs {HEADER_FIELDS}, got {tuple(header)}")
    parts = ([header[name] for name in HEADER_FIELDS], tau_star, ell_star, desired, limits, dof)
    return np.concatenate([np.ravel(np.asarray(p, dtype=np.float64)) for p in parts])


def output_size(n: int) -> int:
    """Length of ``law_hop``'s output: u (3,), e (n,), tau_rate (n,), the twist (3,),
    the singular values (up to 3)."""
    return 9 + 2 * n


@numba.njit(cache=True, nogil=True)
def clamp_taus(
    taus: FloatArray, weights: FloatArray, max_tau: float, limit: float, out: FloatArray
) -> int:
    """Measured tau (n,) [s] clamped to [-A, A] into ``out``; a track of weight 0 (untrusted:
    it only feeds its own motion prior) first, so that it is never refused. TAU_NOT_FINITE if
    any other is NaN or Inf, else TAU_BEYOND_END_FIRE if one is beyond limit = A (1 +
    tolerance), else OK."""
    status = OK
    for i in range(taus.size):
        v = taus[i]
        if math.isnan(v):
            return TAU_NOT_FINITE
        if weights[i] == 0.0:
            v = min(max(v, -max_tau), max_tau)
        if math.isinf(v):
            return TAU_NOT_FINITE
        if abs(v) > limit:
            status = TAU_BEYOND_END_FIRE
        out[i] = min(max(v, -max_tau), max_tau)
    return status


@numba.njit(cache=True, nogil=True)
def tau_rows(tau: FloatArray, ell: FloatArray, max_tau: float) -> FloatArray:
    """J_tau (n, 3) (eq. 16) for tau (n,) [s] in [-A, A] and distances ell (n,) [m]:
    rows [-(A^2 - tau^2) / (A l), tau sqrt(A^2 - tau^2) / (A l), sqrt(A^2 - tau^2)]."""
    out = np.empty((tau.size, 3))
    for i in range(tau.size):
        root = math.sqrt(max(max_tau * max_tau - tau[i] * tau[i], 0.0))
        scale = max_tau * ell[i]
        out[i, 0] = -(root * root) / scale
        out[i, 1] = tau[i] * root / scale
        out[i, 2] = root
    return out


@numba.njit(cache=True, nogil=True)
def interaction_matrix(
    strategy: int, tau: FloatArray, ell: FloatArray, ell_star: FloatArray, desired: FloatArray,
    max_tau: float,
) -> tuple[FloatArray, FloatArray]:
    """(J_hat (n, 3) of the strategy, J_tau (n, 3) at tau and ell, the motion prior's) for
    tau (n,) [s] in [-A, A], distances ell and ell* (n,) [m] and L(s*, ell*) (n, 3)."""
    current = tau_rows(tau, ell, max_tau)
    if strategy == CURRENT:
        return current, current
    if strategy == DESIRED_DISTANCE:
        return tau_rows(tau, ell_star, max_tau), current
    if strategy == DESIRED:
        return desired.copy(), current
    return 0.5 * (current + desired), current


@numba.njit(cache=True, nogil=True)
def adaptive_gain(x: float, at_zero: float, at_infinity: float, slope_at_zero: float) -> float:
    """lambda(x) = (l0 - linf) exp(-l0' x / (l0 - linf)) + linf [1/s]: l0 at x = 0, linf as
    x -> inf, slope -l0' at 0; x = ||e|| / A, so that the gains suit any mic spacing."""
    span = at_zero - at_infinity
    return span * math.exp(-slope_at_zero * x / span) + at_infinity


@numba.njit(cache=True, nogil=True)
def saturate(q: FloatArray, limits: FloatArray) -> bool:
    """Scale q (m,) as a whole, in place, so that every |q_i| <= limits_i: the direction is
    kept. Returns whether it scaled."""
    ratio = 0.0
    for i in range(q.size):
        ratio = max(ratio, abs(q[i]) / limits[i])
    if not ratio > 1.0:
        return False
    for i in range(q.size):
        q[i] /= ratio
    return True


@numba.njit(cache=True, nogil=True)
def _checked_inputs(weights: FloatArray, ell: FloatArray) -> int:
    """BAD_WEIGHTS unless every weight is in [0, 1], NO_WEIGHT unless one is > 0,
    BAD_DISTANCE unless every distance is in (0, inf); else OK (NaN fails every test)."""
    weighted = False
    for i in range(weights.size):
        if not 0.0 <= weights[i] <= 1.0:
            return BAD_WEIGHTS
        weighted = weighted or weights[i] > 0.0
    if not weighted:
        return NO_WEIGHT
    for i in range(ell.size):
        if not 0.0 < ell[i] < math.inf:
            return BAD_DISTANCE
    return OK


@numba.njit(cache=True, nogil=True)
def law_hop(
    hop: FloatArray, task: FloatArray, out: FloatArray
) -> tuple[int, int, int, bool, float, bool, float, float]:
    """One hop of the law: hop = (tau (n) [s], weights (n) in [0, 1], ell (n) [m]), the task
    from ``pack_task``; u = G q, q = -lambda (W^1/2 J_hat G / A)^+ W^1/2 e / A saturated, e =
    tau - tau*, where a row of weight 0 is no part of the task (it would only add a zero
    singular value, and its error must not set the gain).

    Writes u (3,) (mic frame), e (n,) [s], tau_rate = J_tau u (n,) [s/s], the twist (3,) and
    the singular values into ``out`` (``output_size``); returns (status, rank, number of
    singular values, damped, condition number, saturated, gain [1/s], ||e|| [s]).
    """
    n = hop.size // 3
    weights, ell = hop[n:2 * n], hop[2 * n:]
    max_tau, scale = task[MAX_TAU], 1.0 / task[MAX_TAU]
    tau = np.empty(n)
    status = clamp_taus(hop[:n], weights, max_tau, task[TAU_LIMIT], tau)
    if status == OK:
        status = _checked_inputs(weights, ell)
    if status != OK:
        return status, 0, 0, False, 0.0, False, 0.0, 0.0
    m = int(task[N_DOF])
    start = HEADER + 5 * n
    tau_star, ell_star = task[HEADER:HEADER + n], task[HEADER + n:HEADER + 2 * n]
    desired = task[HEADER + 2 * n:start].reshape(n, 3)
    limits, dof = task[start:start + m], task[start + m:start + 4 * m].reshape(3, m)
    jhat, current = interaction_matrix(int(task[STRATEGY]), tau, ell, ell_star, desired, max_tau)
    k = 0
    for i in range(n):
        if weights[i] > 0.0:
            k += 1
    rows = np.empty((k, m))  # W^1/2 J_hat G / A, the rows of weight > 0 only
    weighted_error = np.empty(k)  # W^1/2 e / A
    k, error_sq, used_sq = 0, 0.0, 0.0
    for i in range(n):
        e = tau[i] - tau_star[i]
        out[3 + i] = e
        error_sq += e * e
        if weights[i] > 0.0:
            root_w = math.sqrt(weights[i])
            for j in range(m):
                total = 0.0
                for c in range(3):
                    total += jhat[i, c] * dof[c, j]
                rows[k, j] = root_w * total * scale
            weighted_error[k] = root_w * e * scale
            used_sq += (e * scale) ** 2
            k += 1
    inverse, s, rank, damped, condition = svd_pseudo_inverse(rows, task[RANK_TOLERANCE],
                                                             task[DAMPING])
    error_norm = math.sqrt(error_sq)
    if s[0] <= 0.0:
        return ZERO_TASK, rank, 0, damped, condition, False, 0.0, error_norm
    gain = task[GAIN_VALUE]
    if task[GAIN_KIND] == ADAPTIVE:
        gain = adaptive_gain(math.sqrt(used_sq), gain, task[GAIN_AT_INFINITY], task[GAIN_SLOPE])
    q = np.zeros(m)
    for j in range(m):
        for i in range(k):
            q[j] -= gain * inverse[j, i] * weighted_error[i]
    saturated = saturate(q, limits)
    u = np.zeros(3)
    for c in range(3):
        for j in range(m):
            u[c] += dof[c, j] * q[j]
    linear_x, linear_y, angular_z = base_twist(u[0], u[1], u[2], task[COS_YAW], task[SIN_YAW],
                                               task[OFFSET_X], task[OFFSET_Y])
    twist = (linear_x, 0.0 if task[UNICYCLE] else linear_y, angular_z)
    finite = True
    for i in range(3):
        out[i] = u[i]
        out[3 + 2 * n + i] = twist[i]
        finite = finite and math.isfinite(u[i]) and math.isfinite(twist[i])
    out[6 + 2 * n:6 + 2 * n + s.size] = s
    for i in range(n):  # the motion prior that the tracker takes at the next hop
        out[3 + n + i] = current[i, 0] * u[0] + current[i, 1] * u[1] + current[i, 2] * u[2]
    status = OK if finite else NON_FINITE
    return status, rank, s.size, damped, condition, saturated, gain, error_norm

"""The tracker's per-hop association, compiled with numba.

``association`` decides which GCC peak each track takes; with a few tracks and a few peaks
its cost was Python's (nested lists, a dozen small functions per hop), not the arithmetic. Here
the whole decision is one call on plain arrays: the strong peaks, the gated innovations and
their costs, the global assignment (a shortest-augmenting-path Hungarian solver, exact for
these sizes), the merged tracks and the re-acquisition of lost and new tracks. The rules are
documented in ``association``, which calls these kernels; units are those of its docstrings
(tau [s], variances [s^2]).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

FORBIDDEN = 1e9  # cost of a pair that may never match (a finite cost keeps the solver exact)


class AssociationLimits(NamedTuple):
    """The association's thresholds (``TrackerConfig``), as one argument of the kernels."""

    min_height: float  # a peak lower than this is never a source
    relative_height: float  # ... nor one lower than this share of the hop's highest
    measurement_std_s: float  # [s] of a full-confidence peak
    full_confidence_height: float  # a peak this high has full confidence
    gate_sigmas: float  # gate half-width in innovation sigmas; a miss costs its square
    gate_min_s: float  # [s] the gate is clamped to [gate_min_s, gate_max_s]
    gate_max_s: float
    signature_weight: float  # weight of the signature mismatch in the cost (0: unused)
    min_separation_s: float  # [s] a live track claims the peaks this near, at least
    merge_separation_s: float  # [s] tracks nearer than this take no peak
    reacquire_height: float  # a lost or new track takes only peaks this high ...
    reacquire_relative: float  # ... and this share of the hop's highest


@numba.njit(cache=True, nogil=True)
def _hungarian_rows(cost: FloatArray) -> IntArray:
    """Column of each row (n,) minimising the total cost, for n <= m columns (Kuhn-Munkres
    with row and column potentials, one shortest augmenting path per row)."""
    n, m = cost.shape
    u, v = np.zeros(n + 1), np.zeros(m + 1)
    owner = np.zeros(m + 1, dtype=np.intp)  # 1-based row holding each column, 0: free
    via = np.zeros(m + 1, dtype=np.intp)
    for row in range(1, n + 1):
        owner[0], col = row, 0
        reduced = np.full(m + 1, np.inf)
        done = np.zeros(m + 1, dtype=np.bool_)
        while owner[col] != 0:
            done[col] = True
            r, delta, nxt = owner[col], np.inf, -1
            for j in range(1, m + 1):
                if not done[j]:
                    c = cost[r - 1, j - 1] - u[r] - v[j]
                    if c < reduced[j]:
                        reduced[j], via[j] = c, col
                    if reduced[j] < delta:
                        delta, nxt = reduced[j], j
            for j in range(m + 1):
                if done[j]:
                    u[owner[j]] += delta
                    v[j] -= delta
                else:
                    reduced[j] -= delta
            col = nxt
        while col != 0:  # flip the path back to its start
            prev = via[col]
            owner[col] = owner[prev]
            col = prev
    out = np.full(n, -1, dtype=np.intp)
    for j in range(1, m + 1):
        if owner[j] != 0:
            out[owner[j] - 1] = j - 1
    return out


@numba.njit(cache=True, nogil=True)
def min_cost_assignment(cost: FloatArray) -> IntArray:
    """Column of each row (n,) of a rectangular cost matrix (n, m), -1 for the rows left out
    when n > m; the same optimum as scipy.optimize.linear_sum_assignment."""
    n, m = cost.shape
    if n <= m:
        return _hungarian_rows(cost)
    cols = _hungarian_rows(np.ascontiguousarray(cost.T))
    out = np.full(n, -1, dtype=np.intp)
    for j in range(m):
        out[cols[j]] = j
    return out


@numba.njit(cache=True, nogil=True)
def gated_assignment(y: FloatArray, s: FloatArray, allowed: BoolArray, gate: FloatArray,
                     miss_cost: float, extra: FloatArray, best: FloatArray,
                     use_best: bool) -> IntArray:
    """Peak of each track (n,), -1 for a miss (``association.assign``): cost y^2 / S
    (+ ln(S / best) when ``use_best``) + extra, pairs outside the gate or not allowed excluded,
    a miss costing ``miss_cost``. The global search runs only when tracks contend for peaks."""
    n, k = y.shape
    out = np.full(n, -1, dtype=np.intp)
    if n == 0 or k == 0:
        return out
    cost = np.empty((n, k))
    ok = np.zeros((n, k), dtype=np.bool_)
    contended = False
    col_count = np.zeros(k, dtype=np.intp)
    for i in range(n):
        log_best = math.log(best[i]) if use_best else 0.0
        row_count = 0
        for j in range(k):
            c = y[i, j] * y[i, j] / s[i, j]
            if use_best:
                c = c + math.log(s[i, j]) - log_best
            cost[i, j] = c + extra[i, j]
            if abs(y[i, j]) <= gate[i] and allowed[i, j]:
                ok[i, j] = True
                row_count += 1
                col_count[j] += 1
                if out[i] < 0:
                    out[i] = j  # the row's first admissible peak: the answer without contention
        contended |= row_count > 1
    for j in range(k):
        contended |= col_count[j] > 1
    if not contended:
        for i in range(n):
            if out[i] >= 0 and not cost[i, out[i]] < miss_cost:
                out[i] = -1
        return out
    full = np.full((n, k + n), FORBIDDEN)
    for i in range(n):
        for j in range(k):
            if ok[i, j]:
                full[i, j] = cost[i, j]
        full[i, k + i] = miss_cost
    cols = min_cost_assignment(full)
    for i in range(n):
        out[i] = cols[i] if cols[i] < k and ok[i, cols[i]] else -1
    return out


@numba.njit(cache=True, nogil=True)
def signature_mismatch(band_coherence: FloatArray, profiles: FloatArray) -> FloatArray:
    """(n, k) 1 - cosine between each peak's positive band coherence (k, n_bands) and each
    source's expected profile (n, n_bands), in [0, 1] (``association.signature_cost``)."""
    k, n = band_coherence.shape[0], profiles.shape[0]
    out = np.empty((n, k))
    for i in range(n):
        prof_n = math.sqrt(np.sum(profiles[i] * profiles[i]))
        for j in range(k):
            dot, obs_n = 0.0, 0.0
            for b in range(band_coherence.shape[1]):
                o = max(band_coherence[j, b], 0.0)
                dot += profiles[i, b] * o
                obs_n += o * o
            cos = dot / max(prof_n * math.sqrt(obs_n), 1e-12)
            out[i, j] = 1.0 - min(max(cos, 0.0), 1.0)
    return out


@numba.njit(cache=True, nogil=True)
def measurement_var(height: float, std: float, full_height: float) -> float:
    """Measurement variance [s^2] of a peak (``TdoaTracker._meas_var_scalar``)."""
    quality = min(1.0, max(0.25, height / full_height))
    return (std / quality) ** 2


@numba.njit(cache=True, nogil=True)
def innovations(z: FloatArray, h: FloatArray, lag_s: float, tau: FloatArray, p00: FloatArray,
                u: FloatArray, limits: AssociationLimits
                ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Innovation y (n, k) [s] and its variance S (n, k) [s^2] of peaks (z [s], heights h) for
    tracks (tau [s], p00 [s^2], input rate u [s/s], each (n,)), the gate half-width (n,) [s] and
    the S of a full-confidence peak (n,) [s^2]. The peaks are lag_s old: z + lag_s u is
    compared with tau."""
    n, k = tau.size, z.size
    std, full, sigmas = limits.measurement_std_s, limits.full_confidence_height, limits.gate_sigmas
    y, s = np.empty((n, k)), np.empty((n, k))
    gate, best = np.empty(n), np.empty(n)
    r1 = measurement_var(1.0, std, full)
    for a in range(n):
        shift = lag_s * u[a] - tau[a]
        best[a] = p00[a] + r1  # S of a full-confidence peak: the gate and the likelihood
        width = sigmas * math.sqrt(max(best[a], 0.0))
        gate[a] = min(max(width, limits.gate_min_s), limits.gate_max_s)
        for j in range(k):
            y[a, j] = z[j] + shift
            s[a, j] = p00[a] + measurement_var(h[j], std, full)
    return y, s, gate, best


@numba.njit(cache=True, nogil=True)
def strong_peaks(heights: FloatArray, min_height: float, relative: float) -> IntArray:
    """Indices of the peaks at least max(min_height, relative x the highest) high."""
    floor = max(min_height, relative * heights.max()) if heights.size else 0.0
    return np.nonzero(heights >= floor)[0]


@numba.njit(cache=True, nogil=True)
def associate_peaks(taus: FloatArray, heights: FloatArray, band_coherence: FloatArray,
                    lag_s: float, tau: FloatArray, p00: FloatArray, started: BoolArray,
                    live: BoolArray, u: FloatArray, profiles: FloatArray, limits: AssociationLimits,
                    use_best: bool) -> IntArray:
    """Peak index (into ``taus``) given to each track (n,), or -1 (``associate_identified``).

    taus, heights (k,) highest first, band_coherence (k, n_bands); tracks: tau, p00, u (n,),
    started / live (n,) bool; profiles (n, n_bands), empty when signatures are not used.
    """
    n = tau.size
    picks = np.full(n, -1, dtype=np.intp)
    strong = strong_peaks(heights, limits.min_height, limits.relative_height)
    k = strong.size
    if k == 0:
        return picks
    z, h = taus[strong], heights[strong]
    claimed = np.zeros(k, dtype=np.bool_)
    rows = np.nonzero(live)[0]
    if rows.size:
        _assign_live(z, h, band_coherence[strong], lag_s, tau, p00, u, profiles, rows, limits,
                     use_best, picks, claimed)
    _reacquire(z, h, tau, started, live, limits, picks, claimed)
    for i in range(n):
        if picks[i] >= 0:
            picks[i] = strong[picks[i]]
    return picks


@numba.njit(cache=True, nogil=True)
def _assign_live(z: FloatArray, h: FloatArray, bands: FloatArray, lag_s: float,
                 tau: FloatArray, p00: FloatArray, u: FloatArray, profiles: FloatArray,
                 rows: IntArray, limits: AssociationLimits, use_best: bool, picks: IntArray,
                 claimed: BoolArray) -> None:
    """Global assignment of the strong peaks (z, h) to the live tracks ``rows``; claims the
    peaks within reach of a live track; merged tracks take nothing."""
    n, k = rows.size, z.size
    y, s, gate, best = innovations(z, h, lag_s, tau[rows], p00[rows], u[rows], limits)
    if profiles.shape[0] and limits.signature_weight > 0:
        extra = limits.signature_weight * signature_mismatch(bands, profiles[rows])
    else:
        extra = np.zeros((n, k))
    chosen = gated_assignment(y, s, np.ones((n, k), dtype=np.bool_), gate, limits.gate_sigmas ** 2,
                              extra, best, use_best)
    for a in range(n):
        if chosen[a] >= 0:
            picks[rows[a]] = chosen[a]
            claimed[chosen[a]] = True
        reach = max(gate[a], limits.min_separation_s)
        for j in range(k):
            claimed[j] |= abs(y[a, j]) <= reach
    for a in range(n):  # tracks closer than the merge separation take no peak this hop
        for b in range(n):
            if b != a and abs(tau[rows[a]] - tau[rows[b]]) < limits.merge_separation_s:
                picks[rows[a]] = -1
                break


@numba.njit(cache=True, nogil=True)
def _reacquire(z: FloatArray, h: FloatArray, tau: FloatArray, started: BoolArray,
               live: BoolArray, limits: AssociationLimits, picks: IntArray,
               claimed: BoolArray) -> None:
    """Lost tracks take the free peaks nearest their last tau, jointly; never-started tracks
    then take the highest free peaks, in track order."""
    floor = max(limits.reacquire_height, limits.reacquire_relative * h[0])
    free = np.nonzero(~claimed & (h >= floor))[0]
    lost = np.nonzero(~live & started)[0]
    if lost.size and free.size:
        cost = np.empty((lost.size, free.size))
        for a in range(lost.size):
            for b in range(free.size):
                cost[a, b] = abs(tau[lost[a]] - z[free[b]])
        cols = min_cost_assignment(cost)
        for a in range(lost.size):
            if cols[a] >= 0:
                picks[lost[a]] = free[cols[a]]
                claimed[free[cols[a]]] = True
        free = free[~claimed[free]]
    nxt = 0
    for i in range(tau.size):
        if not live[i] and not started[i] and nxt < free.size:
            picks[i] = free[nxt]
            nxt += 1


def warm_up() -> None:
    """Compile (or load from the cache) every kernel, on tiny inputs."""
    one, two = np.zeros(1), np.zeros(2)
    limits = AssociationLimits(0.05, 0.1, 5e-6, 0.3, 4.0, 2e-5, 6e-5, 0.0, 6e-5, 1e-5, 0.08, 0.5)
    associate_peaks(np.array([1e-4, -2e-4]), np.array([0.5, 0.2]), np.zeros((2, 3)), 0.07, one,
                    one + 1e-10, one > -1, one > -1, one, np.zeros((0, 3)), limits, True)
    associate_peaks(two, two, np.zeros((2, 3)), 0.0, two, two, two > 0, two > 0, two,
                    np.ones((2, 3)), limits, False)
    gated_assignment(np.zeros((2, 2)), np.ones((2, 2)), np.ones((2, 2), dtype=np.bool_), two,
                     1.0, np.zeros((2, 2)), two + 1, True)
    min_cost_assignment(np.ones((3, 2)))

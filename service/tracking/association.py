"""Which GCC peak each track takes, compiled: gated tau distance plus spectral-signature cost.

The cost of giving peak p to track i is its squared normalised innovation y^2 / S (+ ln(S /
S_best) with ``likelihood_cost``: the Gaussian negative log-likelihood; without it a weak peak,
of large S, costs less than a strong one at the same distance) plus ``signature_weight`` times
a signature mismatch in [0, 1]; leaving a track without a peak (a missed detection) costs
gate_sigmas^2, so a peak is taken only when it is better than a miss. The augmented (n, k + n)
problem is solved exactly (a shortest-augmenting-path Hungarian solver: the optimum of
scipy.optimize.linear_sum_assignment) only when tracks contend for peaks. Tracks are rows of
``tracks`` and settings entries of ``par`` (``service.tracking.tracks``); tau [s], S [s^2].
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from service.tracking.tracks import (
    FULL_HEIGHT,
    GATE_MAX,
    GATE_MIN,
    GATE_SIGMAS,
    LIKELIHOOD_COST,
    MERGE_SEP,
    MIN_HEIGHT,
    MIN_RELATIVE,
    MIN_RELATIVE_CLEANED,
    MIN_SEPARATION,
    P00,
    REACQUIRE_HEIGHT,
    REACQUIRE_RELATIVE,
    SIGNATURE_WEIGHT,
    STARTED,
    TAU,
    is_live,
    measurement_var,
    near_a_live_track,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

FORBIDDEN = 1e9  # cost of a pair that may never match (a finite cost keeps the solver exact)


def expected_profiles(band_power: FloatArray) -> FloatArray:
    """Per-band share of each source (n_sources, n_bands) from identified band powers.

    In a mixture, PHAT gives source s in band b a correlation about proportional to its share
    P_sb / sum_s' P_s'b of the power there; that profile is what a peak of s should show.
    """
    power = np.maximum(np.asarray(band_power, dtype=float), 0.0)
    total = power.sum(axis=0, keepdims=True)
    return power / np.where(total > 0, total, 1.0)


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
    """Peak of each track (n,), -1 for a miss : cost y^2 / S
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
    source's expected profile (n, n_bands), in [0, 1] ."""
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
def innovations(z: FloatArray, h: FloatArray, lag_s: float, tau: FloatArray, p00: FloatArray,
                u: FloatArray, par: FloatArray
                ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Innovation y (n, k) [s] and its variance S (n, k) [s^2] of peaks (z [s], heights h) for
    tracks (tau [s], p00 [s^2], input rate u [s/s], each (n,)), the gate half-width (n,) [s]
    (gate_sigmas sqrt(S) of a full-confidence peak, clamped to the gate limits) and that S
    (n,) [s^2]. The peaks are lag_s old: z + lag_s u is compared with tau."""
    n, k = tau.size, z.size
    y, s = np.empty((n, k)), np.empty((n, k))
    gate, best = np.empty(n), np.empty(n)
    r1 = measurement_var(par[FULL_HEIGHT], par)  # a full-confidence peak's variance
    for a in range(n):
        shift = lag_s * u[a] - tau[a]
        best[a] = p00[a] + r1
        width = par[GATE_SIGMAS] * math.sqrt(max(best[a], 0.0))
        gate[a] = min(max(width, par[GATE_MIN]), par[GATE_MAX])
        for j in range(k):
            y[a, j] = z[j] + shift
            s[a, j] = p00[a] + measurement_var(h[j], par)
    return y, s, gate, best


@numba.njit(cache=True, nogil=True)
def strong_peaks(heights: FloatArray, cleaned: bool, par: FloatArray) -> IntArray:
    """Indices of the peaks (heights (k,), highest first) at least ``min_height`` high and at
    least a share of the highest (``min_relative_height``, or ``..._cleaned`` when CLEAN
    removed the sidelobes: ``cleaned``)."""
    if heights.size == 0:
        return np.zeros(0, dtype=np.intp)
    relative = par[MIN_RELATIVE_CLEANED] if cleaned else par[MIN_RELATIVE]
    return np.nonzero(heights >= max(par[MIN_HEIGHT], relative * heights.max()))[0]


@numba.njit(cache=True, nogil=True)
def associate_shared(tracks: FloatArray, u: FloatArray, taus: FloatArray, heights: FloatArray,
                     bands: FloatArray, lag_s: float, cleaned: bool, profiles: FloatArray,
                     par: FloatArray) -> IntArray:
    """Peak index (into ``taus``) given to each track (n,), or -1, when every track may take
    any peak of one GCC (the identified mode):

    1. the strong peaks (``strong_peaks``);
    2. live tracks: global assignment (module docstring), gated; every peak within a live
       track's gate (or the minimum peak separation) is claimed; tracks closer than
       ``merge_separation_s`` take nothing (their one merged peak is biased);
    3. lost tracks take the free peaks (at least the re-acquisition height and share of the
       highest) nearest their last (predicted) tau, jointly; tracks that never started take
       the highest free peaks. Taking the highest peak for a lost track too swapped identities
       after a gap where every track was lost (the sources' heights, not their lags, decided
       who got which).

    tracks (n, N_COLUMNS), u (n,) [s/s]; taus, heights (k,) highest first, bands (k, n_bands)
    their band coherence; profiles (n, n_bands) the sources' expected band profiles, empty
    when signatures are not used.
    """
    n = tracks.shape[0]
    picks = np.full(n, -1, dtype=np.intp)
    strong = strong_peaks(heights, cleaned, par)
    k = strong.size
    if k == 0:
        return picks
    z, h = taus[strong], heights[strong]
    claimed = np.zeros(k, dtype=np.bool_)
    rows = np.array([i for i in range(n) if is_live(tracks[i])], dtype=np.intp)
    if rows.size:
        tau, p00 = tracks[rows, TAU], tracks[rows, P00]
        y, s, gate, best = innovations(z, h, lag_s, tau, p00, u[rows], par)
        if profiles.shape[0] and par[SIGNATURE_WEIGHT] > 0:
            extra = par[SIGNATURE_WEIGHT] * signature_mismatch(bands[strong], profiles[rows])
        else:
            extra = np.zeros((rows.size, k))
        chosen = gated_assignment(y, s, np.ones((rows.size, k), dtype=np.bool_), gate,
                                  par[GATE_SIGMAS] ** 2, extra, best, par[LIKELIHOOD_COST] > 0)
        for a in range(rows.size):
            if chosen[a] >= 0:
                picks[rows[a]] = chosen[a]
                claimed[chosen[a]] = True
            reach = max(gate[a], par[MIN_SEPARATION])
            for j in range(k):
                claimed[j] |= abs(y[a, j]) <= reach
        for a in range(rows.size):
            for b in range(rows.size):
                if b != a and abs(tau[a] - tau[b]) < par[MERGE_SEP]:
                    picks[rows[a]] = -1
                    break
    _reacquire(tracks, z, h, par, picks, claimed)
    for i in range(n):
        if picks[i] >= 0:
            picks[i] = strong[picks[i]]
    return picks


@numba.njit(cache=True, nogil=True)
def _reacquire(tracks: FloatArray, z: FloatArray, h: FloatArray, par: FloatArray,
               picks: IntArray, claimed: BoolArray) -> None:
    """Step 3 of ``associate_shared`` on the strong peaks (z, h), in place."""
    floor = max(par[REACQUIRE_HEIGHT], par[REACQUIRE_RELATIVE] * h[0])
    free = np.nonzero(~claimed & (h >= floor))[0]
    n = tracks.shape[0]
    lost = np.array([i for i in range(n) if tracks[i, STARTED] != 0.0 and not is_live(tracks[i])],
                    dtype=np.intp)
    if lost.size and free.size:
        cost = np.empty((lost.size, free.size))
        for a in range(lost.size):
            for b in range(free.size):
                cost[a, b] = abs(tracks[lost[a], TAU] - z[free[b]])
        cols = min_cost_assignment(cost)
        for a in range(lost.size):
            if cols[a] >= 0:
                picks[lost[a]] = free[cols[a]]
                claimed[free[cols[a]]] = True
        free = free[~claimed[free]]
    nxt = 0
    for i in range(n):
        if tracks[i, STARTED] == 0.0 and nxt < free.size:
            picks[i] = free[nxt]
            nxt += 1


@numba.njit(cache=True, nogil=True)
def associate_banded(tracks: FloatArray, u: FloatArray, taus: FloatArray, heights: FloatArray,
                     owner: IntArray, lag_s: float, cleaned: bool, par: FloatArray) -> IntArray:
    """Peak index (into ``taus``) given to each track (n,), or -1, when track i may take only
    the peaks of its own band's GCC (band-coded sources): the peaks of every band one after the
    other, each band's highest first, ``owner`` (k,) the track of each. Of its band's strong
    peaks (``strong_peaks``) a live track takes the one its gate and cost choose (as
    ``associate_shared``), a waiting one the highest when it reaches the re-acquisition height
    (its own band: no sidelobe rule)."""
    n = tracks.shape[0]
    picks = np.full(n, -1, dtype=np.intp)
    for i in range(n):
        mine = np.nonzero(owner == i)[0]
        strong = mine[strong_peaks(heights[mine], cleaned, par)]
        if strong.size == 0:
            continue
        z, h = taus[strong], heights[strong]
        if is_live(tracks[i]):
            y, s, gate, best = innovations(z, h, lag_s, tracks[i:i + 1, TAU].copy(),
                                           tracks[i:i + 1, P00].copy(), u[i:i + 1], par)
            j = gated_assignment(y, s, np.ones(y.shape, dtype=np.bool_), gate,
                                 par[GATE_SIGMAS] ** 2, np.zeros(y.shape), best,
                                 par[LIKELIHOOD_COST] > 0)[0]
        else:
            j = 0 if h[0] >= par[REACQUIRE_HEIGHT] else -1
        if j >= 0:
            picks[i] = strong[j]
    return picks


@numba.njit(cache=True, nogil=True)
def merged_and_heard(tracks: FloatArray, picks: IntArray, taus: FloatArray,
                     heights: FloatArray, rate: FloatArray, par: FloatArray) -> BoolArray:
    """(n,) per track: live, without a peak this hop, predicted within ``merge_separation_s``
    [s] of another live track, a peak at least ``min_height`` high that near it, and moving
    (its given tau rate ``rate`` is finite and not 0).

    While the array moves, such a track coasts without becoming lost for up to
    ``merged_lost_after_s`` (its confidence has faded to 0 after ``lost_after_s``, so the servo
    counts it as missing): two sources that close give one merged peak that neither may take
    (its position is biased), and once lost after ``lost_after_s`` they re-acquired whatever
    free peak was nearest — in the bench's moving array two sources crossing, or meeting at
    end-fire, lost both tracks and one came back on a reflection or on a third source 200 us
    away. Held still they would stay merged for good (Fig. 4 run 17 then held throughout), so
    there the old rule stands."""
    sep = par[MERGE_SEP]
    near = near_a_live_track(tracks, sep)
    out = np.zeros(tracks.shape[0], dtype=np.bool_)
    for i in range(tracks.shape[0]):
        moving = math.isfinite(rate[i]) and rate[i] != 0.0
        if picks[i] >= 0 or not near[i] or not moving or not is_live(tracks[i]):
            continue
        for j in range(taus.size):
            if heights[j] >= par[MIN_HEIGHT] and abs(taus[j] - tracks[i, TAU]) < sep:
                out[i] = True
                break
    return out

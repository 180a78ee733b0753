"""Global assignment of GCC peaks to tracks: gated tau distance plus spectral-signature cost.

The cost of giving peak p to track i is its squared normalised innovation y^2 / S plus
``signature_weight`` times a signature mismatch in [0, 1]; leaving a track without a peak
(a missed detection) costs gate_sigmas^2, so a peak is taken only when it is better than a
miss. scipy.optimize.linear_sum_assignment solves the augmented (n, k + n) problem.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

from service.dsp.gcc_phat import GccResult
from service.messages import TrackState
from service.tracking.config import TrackerConfig
from service.tracking.tracks import Track

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

_FORBIDDEN = 1e9


def expected_profiles(band_power: FloatArray) -> FloatArray:
    """Per-band share of each source (n_sources, n_bands) from identified band powers.

    In a mixture, PHAT gives source s in band b a correlation about proportional to its share
    P_sb / sum_s' P_s'b of the power there; that profile is what a peak of s should show.
    """
    power = np.maximum(np.asarray(band_power, dtype=float), 0.0)
    total = power.sum(axis=0, keepdims=True)
    return power / np.where(total > 0, total, 1.0)


def signature_cost(band_coherence: FloatArray, profiles: FloatArray) -> FloatArray:
    """Mismatch (n_sources, k) in [0, 1]: 1 - cosine between each peak's positive band
    coherence (k, n_bands) and each source's expected profile (n_sources, n_bands)."""
    obs = np.maximum(band_coherence, 0.0)
    obs_n = np.sqrt((obs * obs).sum(axis=1))  # = np.linalg.norm(obs, axis=1), fewer calls
    prof_n = np.sqrt((profiles * profiles).sum(axis=1))
    cos = (profiles @ obs.T) / np.maximum(prof_n[:, None] * obs_n[None, :], 1e-12)
    return 1.0 - np.minimum(np.maximum(cos, 0.0), 1.0)


def assign(
    innovation: FloatArray,
    variance: FloatArray,
    allowed: npt.NDArray[np.bool_],
    gate_s: FloatArray,
    miss_cost: float,
    extra_cost: FloatArray | None = None,
    best_variance: FloatArray | None = None,
) -> IntArray:
    """Peak index for each track (n,), -1 for a missed detection.

    innovation, variance : (n, k) y [s] and S [s^2] of peak p for track i.
    allowed : (n, k) bool, False where a pair may never match (another band, a lost track).
    gate_s : (n,) gate half-width [s] on |y|.
    extra_cost : (n, k) added cost (signature mismatch times its weight), or None.
    best_variance : (n,) S of a full-confidence peak per track; when given, the cost is the
        Gaussian negative log-likelihood y^2 / S + ln(S / best): without the log term a weak
        peak (large S) costs less than a strong one at the same distance.
    """
    picked = assign_rows(
        np.asarray(innovation, dtype=float).tolist(), np.asarray(variance, dtype=float).tolist(),
        np.asarray(allowed, dtype=bool).tolist(), np.asarray(gate_s, dtype=float).tolist(),
        miss_cost, None if extra_cost is None else np.asarray(extra_cost, dtype=float).tolist(),
        None if best_variance is None else np.asarray(best_variance, dtype=float).tolist(),
    )
    return np.array(picked, dtype=np.intp)


def assign_rows(
    y: list[list[float]], s: list[list[float]], allowed: list[list[bool]] | None,
    gate_s: list[float], miss_cost: float, extra: list[list[float]] | None = None,
    best: list[float] | None = None,
) -> list[int]:
    """``assign`` on nested lists (allowed None: every pair). A few tracks by a few peaks:
    plain floats are several times cheaper than numpy at this size; scipy only on contention."""
    n = len(y)
    k = len(y[0]) if n else 0
    if n == 0 or k == 0:
        return [-1] * n
    cost, ok = _costs(y, s, allowed, gate_s, extra, best)
    per_row = [sum(r) for r in ok]
    if max(per_row) == 0:
        return [-1] * n
    per_col = [sum(c) for c in zip(*ok, strict=True)]
    if max(per_row) <= 1 and max(per_col) <= 1:  # no contention: no search
        return [r.index(True) if per_row[i] and cost[i][r.index(True)] < miss_cost else -1
                for i, r in enumerate(ok)]
    full = np.full((n, k + n), _FORBIDDEN)
    full[:, :k] = np.where(ok, cost, _FORBIDDEN)
    full[np.arange(n), k + np.arange(n)] = miss_cost
    rows, cols = linear_sum_assignment(full)
    out = [-1] * n
    for i, j in zip(rows.tolist(), cols.tolist(), strict=True):
        if j < k and ok[i][j]:
            out[i] = j
    return out


def _costs(
    y: list[list[float]], s: list[list[float]], allowed: list[list[bool]] | None,
    gate_s: list[float], extra: list[list[float]] | None, best: list[float] | None,
) -> tuple[list[list[float]], list[list[bool]]]:
    """Cost (n, k) of each pair (see ``assign``) and whether it passes the gate and is allowed."""
    cost, ok = [], []
    for i, (y_row, s_row) in enumerate(zip(y, s, strict=True)):
        gate, free = gate_s[i], None if allowed is None else allowed[i]
        c_row = [v * v / w for v, w in zip(y_row, s_row, strict=True)]
        if best is not None:
            log_best = math.log(best[i])
            c_row = [c + math.log(w) - log_best for c, w in zip(c_row, s_row, strict=True)]
        if extra is not None:
            c_row = [c + e for c, e in zip(c_row, extra[i], strict=True)]
        cost.append(c_row)
        ok.append([abs(v) <= gate and (free is None or free[j]) for j, v in enumerate(y_row)])
    return cost, ok


Pick = tuple[float, float, float]  # (tau [s], height [1], lag [s]) given to one track
MeasVar = Callable[[FloatArray], FloatArray]  # peak heights -> measurement variances [s^2]


def _live(tracks: Sequence[Track]) -> list[int]:
    return [i for i, t in enumerate(tracks) if t.started and t.state is not TrackState.LOST]


def _innovations(
    tracks: Sequence[Track], rows: list[int], result: GccResult, u: FloatArray,
    cfg: TrackerConfig, meas_var: MeasVar,
) -> tuple[list[list[float]], list[list[float]], list[float], list[float]]:
    """y (n, k) [s], S (n, k) [s^2], gate half-widths (n,) [s] and the S of a full-confidence
    peak (n,) [s^2] of live tracks vs peaks, as lists (see ``assign_rows``)."""
    taus, rates = result.taus.tolist(), u.tolist()
    shift = [result.lag_s * rates[i] - tracks[i].tau for i in rows]  # (n,) [s]
    y = [[z + c for z in taus] for c in shift]
    p00 = [tracks[i].p00 for i in rows]
    r = meas_var(result.heights).tolist()
    s = [[p + v for v in r] for p in p00]
    r1 = float(meas_var(1.0))
    best = [p + r1 for p in p00]  # S of a full-confidence peak: the gate and the likelihood
    lo, hi = cfg.gate_min_s, cfg.gate_max_s
    width = [min(max(cfg.gate_sigmas * math.sqrt(max(b, 0.0)), lo), hi) for b in best]
    return y, s, width, best


def _strong(result: GccResult, cfg: TrackerConfig) -> GccResult:
    """The peaks high enough to be sources (absolutely and relative to the highest)."""
    if result.heights.size == 0:
        return result
    heights = result.heights.tolist()
    relative = cfg.min_relative_height_cleaned if result.cleaned else cfg.min_relative_height
    floor = max(cfg.min_height, relative * max(heights))
    if all(h >= floor for h in heights):
        return result
    keep = result.heights >= floor
    return GccResult(result.taus[keep], result.heights[keep], result.band_coherence[keep],
                     result.band_power, result.lag_s, result.check, result.cleaned)


def _drop_merged(tracks: Sequence[Track], rows: list[int], picks: list[Pick | None],
                 separation: float) -> None:
    """Tracks closer than ``separation`` [s] to another live track take no peak this hop."""
    for a in rows:
        if any(b != a and abs(tracks[a].tau - tracks[b].tau) < separation for b in rows):
            picks[a] = None


def associate_identified(
    tracks: Sequence[Track], result: GccResult, u: FloatArray, cfg: TrackerConfig,
    meas_var: MeasVar, profiles: FloatArray | None, min_separation_s: float,
) -> list[Pick | None]:
    """Peaks of one GCC for every track: global assignment for live tracks, then lost or
    never-started tracks take the highest unclaimed peak away from every live track."""
    res = _strong(result, cfg)
    picks: list[Pick | None] = [None] * len(tracks)
    if res.taus.size == 0:
        return picks
    rows = _live(tracks)
    taus, heights = res.taus.tolist(), res.heights.tolist()
    claimed = [False] * len(taus)
    if rows:
        y, s, gate, best = _innovations(tracks, rows, res, u, cfg, meas_var)
        extra = None
        if profiles is not None and cfg.signature_weight > 0:
            mismatch = signature_cost(res.band_coherence, profiles[rows])
            extra = (cfg.signature_weight * mismatch).tolist()
        chosen = assign_rows(y, s, None, gate, cfg.gate_sigmas**2, extra,
                             best if cfg.likelihood_cost else None)
        for row, j in enumerate(chosen):
            if j >= 0:
                picks[rows[row]] = (taus[j], heights[j], res.lag_s)
                claimed[j] = True
        reach = [max(g, min_separation_s) for g in gate]
        for y_row, r in zip(y, reach, strict=True):
            claimed = [c or abs(v) <= r for c, v in zip(claimed, y_row, strict=True)]
        _drop_merged(tracks, rows, picks, cfg.merge_separation_s)
    _reacquire(tracks, [i for i in range(len(tracks)) if i not in rows], res, claimed, picks,
               cfg)
    return picks


def _reacquire(tracks: Sequence[Track], waiting: list[int], res: GccResult,
               claimed: list[bool], picks: list[Pick | None], cfg: TrackerConfig) -> None:
    """Lost tracks take the free peaks nearest their last (predicted) tau, jointly; tracks that
    never started take the highest free peak. Taking the highest peak for a lost track too
    swapped identities after a gap where every track was lost (the sources' heights, not
    their lags, decided who got which)."""
    taus, heights = res.taus.tolist(), res.heights.tolist()
    floor = max(cfg.reacquire_height, cfg.reacquire_relative * heights[0])
    free = [j for j, (c, h) in enumerate(zip(claimed, heights, strict=True))
            if not c and h >= floor]
    lost = [i for i in waiting if tracks[i].started]
    if lost and free:
        cost = np.abs(np.subtract.outer([tracks[i].tau for i in lost], [taus[j] for j in free]))
        for a, b in zip(*linear_sum_assignment(cost), strict=True):
            j = free[int(b)]
            picks[lost[int(a)]] = (taus[j], heights[j], res.lag_s)
            claimed[j] = True
        free = [j for j in free if not claimed[j]]
    for i, j in zip([i for i in waiting if not tracks[i].started], free, strict=False):
        picks[i] = (taus[j], heights[j], res.lag_s)  # peaks come highest first


def associate_bands(
    tracks: Sequence[Track], results: Sequence[GccResult], u: FloatArray, cfg: TrackerConfig,
    meas_var: MeasVar,
) -> list[Pick | None]:
    """Band-coded sources: track i only ever takes a peak of its own band's GCC."""
    picks: list[Pick | None] = [None] * len(tracks)
    live = set(_live(tracks))
    for i, result in enumerate(results):
        res = _strong(result, cfg)
        if res.taus.size == 0:
            continue
        if i in live:
            y, s, gate, best = _innovations(tracks, [i], res, u, cfg, meas_var)
            j = assign_rows(y, s, None, gate, cfg.gate_sigmas**2, None,
                            best if cfg.likelihood_cost else None)[0]
        else:
            j = 0 if res.heights[0] >= cfg.reacquire_height else -1  # own band: no sidelobe rule
        if j >= 0:
            picks[i] = (float(res.taus[j]), float(res.heights[j]), res.lag_s)
    return picks

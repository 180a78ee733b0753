"""Global assignment of GCC peaks to tracks: gated tau distance plus spectral-signature cost.

The cost of giving peak p to track i is its squared normalised innovation y^2 / S plus
``signature_weight`` times a signature mismatch in [0, 1]; leaving a track without a peak
(a missed detection) costs gate_sigmas^2, so a peak is taken only when it is better than a
miss. The augmented (n, k + n) problem is solved exactly (``compiled``, the optimum of
scipy.optimize.linear_sum_assignment) only when tracks contend for peaks.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from service.dsp.gcc_phat import GccPhat, GccResult
from service.messages import TrackState
from service.tracking import compiled
from service.tracking.config import TrackerConfig
from service.tracking.tracks import Track

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]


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
    return compiled.signature_mismatch(np.asarray(band_coherence, dtype=float),
                                       np.asarray(profiles, dtype=float))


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
    y = np.asarray(innovation, dtype=float)
    extra = np.zeros_like(y) if extra_cost is None else np.asarray(extra_cost, dtype=float)
    best = np.ones(y.shape[0]) if best_variance is None else np.asarray(best_variance, float)
    return compiled.gated_assignment(
        y, np.asarray(variance, dtype=float), np.asarray(allowed, dtype=bool),
        np.asarray(gate_s, dtype=float), float(miss_cost), extra, best, best_variance is not None,
    )


Pick = tuple[float, float, float]  # (tau [s], height [1], lag [s]) given to one track


# _limits of the configurations in use, by (id(cfg), cleaned, min_separation_s), each with its
# configuration (kept alive: its id is not reused while it is here)
_KNOWN_LIMITS: dict[tuple[int, bool, float], tuple[TrackerConfig, compiled.AssociationLimits]] = {}


def _limits(cfg: TrackerConfig, cleaned: bool, min_separation_s: float
            ) -> compiled.AssociationLimits:
    """The thresholds of the association kernels for a hop (cleaned: CLEAN picked its peaks);
    the configuration is frozen, so they are worked out once per configuration."""
    key = (id(cfg), cleaned, min_separation_s)
    known = _KNOWN_LIMITS.get(key)
    if known is not None and known[0] is cfg:
        return known[1]
    if len(_KNOWN_LIMITS) > 64:
        _KNOWN_LIMITS.clear()
    limits = _limits_of(cfg, cleaned, min_separation_s)
    _KNOWN_LIMITS[key] = (cfg, limits)
    return limits


def _limits_of(cfg: TrackerConfig, cleaned: bool, min_separation_s: float
               ) -> compiled.AssociationLimits:
    relative = cfg.min_relative_height_cleaned if cleaned else cfg.min_relative_height
    return compiled.AssociationLimits(
        float(cfg.min_height), float(relative), float(cfg.measurement_std_s),
        float(cfg.full_confidence_height), float(cfg.gate_sigmas), float(cfg.gate_min_s),
        float(cfg.gate_max_s), float(cfg.signature_weight), float(min_separation_s),
        float(cfg.merge_separation_s), float(cfg.reacquire_height),
        float(cfg.reacquire_relative),
    )


def _track_arrays(tracks: Sequence[Track]) -> tuple[FloatArray, FloatArray, BoolArray, BoolArray]:
    """tau [s], p00 [s^2], started and live (started, not lost) of each track, (n,) each."""
    tau = np.array([t.tau for t in tracks])
    p00 = np.array([t.p00 for t in tracks])
    started = np.array([t.started for t in tracks], dtype=bool)
    live = np.array([t.started and t.state is not TrackState.LOST for t in tracks], dtype=bool)
    return tau, p00, started, live


def associate_identified(
    tracks: Sequence[Track], result: GccResult, u: FloatArray, cfg: TrackerConfig,
    profiles: FloatArray | None, min_separation_s: float,
) -> list[Pick | None]:
    """Peaks of one GCC for every track (``compiled.associate_peaks``, one call per hop):

    1. the strong peaks: at least ``min_height`` and a share of the highest;
    2. live tracks: global assignment on y^2 / S (+ ln S / S_best with ``likelihood_cost``,
       + the signature mismatch), gated at ``gate_sigmas`` (clamped to the gate limits), a
       miss costing gate_sigmas^2; every peak within a live track's gate (or the minimum peak
       separation) is claimed; tracks closer than ``merge_separation_s`` take nothing;
    3. lost tracks take the free peaks (at least the re-acquisition height) nearest their last
       (predicted) tau, jointly; tracks that never started take the highest free peak. Taking
       the highest peak for a lost track too swapped identities after a gap where every track
       was lost (the sources' heights, not their lags, decided who got which).
    """
    picks: list[Pick | None] = [None] * len(tracks)
    if result.taus.size == 0:
        return picks
    tau, p00, started, live = _track_arrays(tracks)
    use_signature = profiles is not None and cfg.signature_weight > 0
    chosen = compiled.associate_peaks(
        result.taus, result.heights, result.band_coherence, result.lag_s, tau, p00, started,
        live, np.asarray(u, dtype=float), profiles if use_signature else _NO_PROFILES,
        _limits(cfg, result.cleaned, min_separation_s), cfg.likelihood_cost,
    )
    taus, heights = result.taus.tolist(), result.heights.tolist()
    for i, j in enumerate(chosen.tolist()):
        if j >= 0:
            picks[i] = (taus[j], heights[j], result.lag_s)
    return picks


_NO_PROFILES = np.zeros((0, 1))


def associate_bands(
    tracks: Sequence[Track], results: Sequence[GccResult], u: FloatArray, cfg: TrackerConfig,
) -> list[Pick | None]:
    """Band-coded sources: track i only ever takes a peak of its own band's GCC (the strong
    peaks of step 1 above; a live track by its gate and likelihood, a waiting one the highest
    peak when it reaches the re-acquisition height: its own band, no sidelobe rule)."""
    picks: list[Pick | None] = [None] * len(tracks)
    tau, p00, _, live = _track_arrays(tracks)
    rate = np.asarray(u, dtype=float)
    for i, result in enumerate(results):
        if result.taus.size == 0:
            continue
        limits = _limits(cfg, result.cleaned, 0.0)
        strong = compiled.strong_peaks(result.heights, limits.min_height, limits.relative_height)
        if strong.size == 0:
            continue
        z, h = result.taus[strong], result.heights[strong]
        if live[i]:
            row = slice(i, i + 1)
            y, s, gate, best = compiled.innovations(z, h, result.lag_s, tau[row], p00[row],
                                                    rate[row], limits)
            j = int(assign(y, s, np.ones_like(y, dtype=bool), gate, cfg.gate_sigmas**2, None,
                           best if cfg.likelihood_cost else None)[0])
        else:
            j = 0 if h[0] >= cfg.reacquire_height else -1
        if j >= 0:
            picks[i] = (float(z[j]), float(h[j]), result.lag_s)
    return picks


def jointly_refined(picks: list[Pick | None], gcc: GccPhat) -> list[Pick | None]:
    """The peaks given to tracks refined jointly (their kernels bias one another)."""
    idx = [i for i, p in enumerate(picks) if p is not None]
    if len(idx) < 2:
        return picks
    taus = np.array([picks[i][0] for i in idx])  # type: ignore[index]
    heights = np.array([picks[i][1] for i in idx])  # type: ignore[index]
    refined, _ = gcc.deflate(taus, heights)
    out = list(picks)
    for i, tau in zip(idx, refined.tolist(), strict=True):
        out[i] = (tau, picks[i][1], picks[i][2])  # type: ignore[index]
    return out

"""Python reference of the tracker's per-hop maths (``service.tracking.hop``), for the tests.

Plain floats for the Kalman maths, numpy for the peaks and scipy's ``linear_sum_assignment``
for every assignment (the product has its own Hungarian solver and a shortcut when no two
tracks contend). Units as in ``service.tracking.tracks``: tau [s], b [s/s], variances [s^2].
The compiled hop is compared with this at stated tolerances, never bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from service.dsp.gcc_phat import GccPhat, GccResult
from service.messages import SourceTdoa, TrackState
from service.tracking.association import expected_profiles
from service.tracking.config import TdoaConfig, TrackerConfig
from service.tracking.identification import Identity

FORBIDDEN = 1e9
Refine = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass
class Track:
    """One source's track: tau, b, covariance (p00, p01, p11), state, coast time, confidence."""

    tau: float = 0.0
    bias: float = 0.0
    p00: float = 0.0
    p01: float = 0.0
    p11: float = 0.0
    state: TrackState = TrackState.LOST
    started: bool = False
    coast_s: float = 0.0
    confidence: float = 0.0

    @property
    def live(self) -> bool:
        return self.started and self.state is not TrackState.LOST


@dataclass(frozen=True)
class Settings:
    """The tracker's configuration, the pair's tau reach [s] and the minimum peak separation."""

    cfg: TrackerConfig
    reach: float
    min_separation_s: float


def clip(x: float, bound: float) -> float:
    return max(-bound, min(bound, x))


def start(t: Track, tau: float, tau_std: float, st: Settings) -> None:
    t.tau, t.bias = clip(tau, st.reach), 0.0
    t.p00, t.p01, t.p11 = tau_std**2, 0.0, st.cfg.init_rate_std**2
    t.state, t.started, t.coast_s, t.confidence = TrackState.COASTING, True, 0.0, 0.0


def measurement_var(height: float, cfg: TrackerConfig) -> float:
    quality = min(1.0, max(0.25, height / cfg.full_confidence_height))
    return (cfg.measurement_std_s / quality) ** 2


def predict(t: Track, dt: float, u: float, known: bool, st: Settings) -> None:
    cfg = st.cfg
    if known and u == 0.0 and t.state is not TrackState.TRACKING:
        t.bias = 0.0  # commanded still and no measurement: static sources do not move
    if not t.started or dt <= 0.0:
        return
    q = (cfg.rate_noise_aided if known else cfg.rate_noise_free) ** 2
    t.tau = clip(t.tau + dt * (u + t.bias), st.reach)
    t.p00 += 2 * dt * t.p01 + dt**2 * t.p11 + q * dt**3 / 3 + cfg.tau_noise**2 * dt
    t.p01 += dt * t.p11 + q * dt**2 / 2
    t.p11 += q * dt
    t.coast_s += dt


def update(t: Track, z: float, h: float, lag: float, u: float, inflation: float,
           start_std: float, st: Settings) -> float:
    cfg = st.cfg
    if not t.started:
        start(t, z, start_std, st)
    y, s = z + lag * u - t.tau, t.p00 + measurement_var(h, cfg) * inflation
    k0, k1 = t.p00 / s, t.p01 / s
    t.tau = clip(t.tau + k0 * y, st.reach)
    t.bias = clip(t.bias + k1 * y, cfg.max_rate)
    t.p00, t.p01, t.p11 = t.p00 - k0 * k0 * s, t.p01 - k0 * k1 * s, t.p11 - k1 * k1 * s
    t.coast_s, t.state = 0.0, TrackState.TRACKING
    t.confidence = min(1.0, max(0.0, h / cfg.full_confidence_height))
    return t.confidence


def coast(t: Track, merged: bool, valid: bool, cfg: TrackerConfig) -> float:
    limit = max(cfg.lost_after_s, cfg.merged_lost_after_s) if merged else cfg.lost_after_s
    if t.live and t.coast_s <= limit:
        t.state = TrackState.COASTING
        return t.confidence * max(0.0, 1.0 - t.coast_s / cfg.lost_after_s) if valid else 0.0
    t.state = TrackState.LOST
    return 0.0


def message(t: Track, confidence: float, st: Settings) -> SourceTdoa:
    conf = 0.0 if t.state is TrackState.LOST else min(1.0, max(0.0, confidence))
    return SourceTdoa(t.tau, math.sqrt(max(t.p00, 0.0)), conf, t.state)


def strong(heights: np.ndarray, cleaned: bool, cfg: TrackerConfig) -> np.ndarray:
    if heights.size == 0:
        return np.zeros(0, dtype=int)
    relative = cfg.min_relative_height_cleaned if cleaned else cfg.min_relative_height
    return np.nonzero(heights >= max(cfg.min_height, relative * heights.max()))[0]


def gated_costs(tracks: list[Track], u: list[float], z: np.ndarray, h: np.ndarray, lag: float,
                cfg: TrackerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Innovations y (n, k), the negative log-likelihood costs (n, k) and the gates (n,)."""
    p00 = np.array([t.p00 for t in tracks])[:, None]
    y = z[None, :] + lag * np.array(u)[:, None] - np.array([t.tau for t in tracks])[:, None]
    s = p00 + np.array([measurement_var(x, cfg) for x in h])[None, :]
    best = p00 + measurement_var(cfg.full_confidence_height, cfg)
    gate = np.clip(cfg.gate_sigmas * np.sqrt(best[:, 0]), cfg.gate_min_s, cfg.gate_max_s)
    cost = y * y / s + (np.log(s / best) if cfg.likelihood_cost else 0.0)
    return y, cost, gate


def assign(y: np.ndarray, cost: np.ndarray, gate: np.ndarray, miss: float) -> list[int]:
    """Each row's column (-1: a miss costing ``miss``), the augmented problem solved whole."""
    n, k = cost.shape
    full = np.full((n, k + n), FORBIDDEN)
    ok = np.abs(y) <= gate[:, None]
    full[:, :k] = np.where(ok, cost, FORBIDDEN)
    full[np.arange(n), k + np.arange(n)] = miss
    rows, cols = linear_sum_assignment(full)
    out = [-1] * n
    for r, c in zip(rows, cols, strict=True):
        out[r] = int(c) if c < k and ok[r, c] else -1
    return out


def signature_mismatch(bands: np.ndarray, profiles: np.ndarray) -> np.ndarray:
    obs = np.maximum(bands, 0.0)
    norm = np.linalg.norm(profiles, axis=1)[:, None] * np.linalg.norm(obs, axis=1)[None, :]
    return 1.0 - np.clip(profiles @ obs.T / np.maximum(norm, 1e-12), 0.0, 1.0)


def associate_shared(tracks: list[Track], u: list[float], peaks: GccResult,
                     profiles: np.ndarray | None, st: Settings) -> list[int]:
    cfg, n = st.cfg, len(tracks)
    picks = [-1] * n
    idx = strong(peaks.heights, peaks.cleaned, cfg)
    if idx.size == 0:
        return picks
    z, h = peaks.taus[idx], peaks.heights[idx]
    claimed = np.zeros(idx.size, dtype=bool)
    live = [i for i in range(n) if tracks[i].live]
    if live:
        y, cost, gate = gated_costs([tracks[i] for i in live], [u[i] for i in live], z, h,
                                    peaks.lag_s, cfg)
        if profiles is not None and cfg.signature_weight > 0:
            cost = cost + cfg.signature_weight * signature_mismatch(peaks.band_coherence[idx],
                                                                    profiles[live])
        for a, j in enumerate(assign(y, cost, gate, cfg.gate_sigmas**2)):
            if j >= 0:
                picks[live[a]] = j
                claimed[j] = True
            claimed |= np.abs(y[a]) <= max(gate[a], st.min_separation_s)
        for a in live:
            if any(b != a and abs(tracks[a].tau - tracks[b].tau) < cfg.merge_separation_s
                   for b in live):
                picks[a] = -1
    floor = max(cfg.reacquire_height, cfg.reacquire_relative * h[0])
    free = [j for j in range(idx.size) if not claimed[j] and h[j] >= floor]
    lost = [i for i in range(n) if tracks[i].started and not tracks[i].live]
    if lost and free:
        cost = np.array([[abs(tracks[i].tau - z[j]) for j in free] for i in lost])
        for r, c in zip(*linear_sum_assignment(cost), strict=True):
            picks[lost[r]] = free[c]
        free = [j for j in free if j not in picks]
    waiting = [i for i in range(n) if not tracks[i].started]
    for i, j in zip(waiting, free, strict=False):
        picks[i] = j
    return [int(idx[j]) if j >= 0 else -1 for j in picks]


def associate_banded(tracks: list[Track], u: list[float], results: list[GccResult],
                     st: Settings) -> list[int | None]:
    """Track i's peak index into ``results[i]``, or None."""
    cfg, picks = st.cfg, []
    for i, r in enumerate(results):
        idx = strong(r.heights, r.cleaned, cfg)
        j = -1
        if idx.size and tracks[i].live:
            y, cost, gate = gated_costs([tracks[i]], [u[i]], r.taus[idx], r.heights[idx],
                                        r.lag_s, cfg)
            j = assign(y, cost, gate, cfg.gate_sigmas**2)[0]
        elif idx.size and r.heights[idx[0]] >= cfg.reacquire_height:
            j = 0
        picks.append(int(idx[j]) if j >= 0 else None)
    return picks


def near_a_live_track(tracks: list[Track], separation_s: float) -> list[bool]:
    return [any(j != i and o.live and abs(o.tau - t.tau) < separation_s
                for j, o in enumerate(tracks)) for i, t in enumerate(tracks)]


def merged_and_heard(tracks: list[Track], picks: list, peaks: GccResult, rate: np.ndarray,
                     cfg: TrackerConfig) -> list[bool]:
    sep = cfg.merge_separation_s
    near = near_a_live_track(tracks, sep)
    heard = peaks.taus[peaks.heights >= cfg.min_height]
    return [picks[i] is None and near[i] and bool(np.isfinite(rate[i]) and rate[i] != 0.0)
            and t.live and bool(np.any(np.abs(heard - t.tau) < sep))
            for i, t in enumerate(tracks)]


def hop(tracks: list[Track], results: list[GccResult], dt: float, rate: np.ndarray,
        st: Settings, profiles: np.ndarray | None = None, refine: Refine | None = None,
        banded: bool = False) -> list[SourceTdoa]:
    """One tracking hop on the front-ends' results (one, or one per band when ``banded``)."""
    cfg = st.cfg
    known = [bool(math.isfinite(r)) for r in rate]
    u = [float(r) if k else 0.0 for r, k in zip(rate, known, strict=True)]
    for t, ui, k in zip(tracks, u, known, strict=True):
        predict(t, dt, ui, k, st)
    valid = all(r.valid for r in results)
    peaks: list[tuple[float, float] | None] = [None] * len(tracks)
    if valid and banded:
        for i, j in enumerate(associate_banded(tracks, u, results, st)):
            if j is not None:
                peaks[i] = (results[i].taus[j], results[i].heights[j])
    elif valid and results[0].taus.size:
        for i, j in enumerate(associate_shared(tracks, u, results[0], profiles, st)):
            if j >= 0:
                peaks[i] = (results[0].taus[j], results[0].heights[j])
    crowded = near_a_live_track(tracks, cfg.interference_separation_s)
    merged = [False] * len(tracks)
    if valid and not banded and None in peaks:
        merged = merged_and_heard(tracks, peaks, results[0], rate, cfg)
    taken = [i for i, p in enumerate(peaks) if p is not None]
    if refine is not None and len(taken) >= 2:
        zs, _ = refine(np.array([peaks[i][0] for i in taken]),  # type: ignore[index]
                       np.array([peaks[i][1] for i in taken]))  # type: ignore[index]
        for i, z in zip(taken, zs, strict=True):
            peaks[i] = (float(z), peaks[i][1])  # type: ignore[index]
    out = []
    for i, t in enumerate(tracks):
        p = peaks[i]
        if p is None:
            conf = coast(t, merged[i], valid, cfg)
        else:
            inflation = cfg.interference_inflation if crowded[i] else 1.0
            conf = update(t, p[0], p[1], results[0].lag_s, u[i], inflation, 4 * cfg.init_std_s,
                          st)
        out.append(message(t, conf, st))
    return out


def identification_hop(tracks: list[Track], index: int, result: GccResult, dt: float,
                       st: Settings) -> list[SourceTdoa]:
    conf = 0.0
    if result.valid and result.taus.size:
        predict(tracks[index], dt, 0.0, False, st)
        conf = update(tracks[index], result.taus[0], result.heights[0], result.lag_s, 0.0, 1.0,
                      st.cfg.init_std_s, st)
    return [message(t, conf if i == index else 0.0, st) for i, t in enumerate(tracks)]


def rate_hint(tracks: list[Track], rate: np.ndarray) -> float | None:
    u = [float(r) if math.isfinite(r) else 0.0 for r in rate]
    speeds = [abs(u[i] + t.bias) for i, t in enumerate(tracks) if t.live]
    if not speeds:
        return None
    fastest = max(speeds)
    return fastest if bool(np.isfinite(rate).any()) or fastest > 0 else None


class ReferenceTracker:
    """The identified mode from a stored identity, hop by hop on whole windows: the product's
    front-end (``GccPhat.process``) and this module's tracking."""

    def __init__(self, config: TdoaConfig, identity: Identity, max_tau: float,
                 sample_rate: int) -> None:
        gcfg, tcfg = config.gcc, config.tracker
        self.gcc = GccPhat(gcfg, sample_rate, max_tau)
        reach = max_tau + gcfg.margin_samples / sample_rate
        self.settings = Settings(tcfg, reach, gcfg.min_peak_separation_samples / sample_rate)
        self.tracks = [Track() for _ in identity.sources]
        for t, s in zip(self.tracks, identity.sources, strict=True):
            start(t, s.tau_s, max(tcfg.init_std_s, s.tau_std_s), self.settings)
        profiles = expected_profiles(identity.band_power())
        useful = tcfg.signature_weight > 0 and float(np.ptp(profiles, axis=0).max()) > 0.2
        self.profiles = profiles if useful else None
        self.hop_s = gcfg.hop / sample_rate

    def hop(self, window: np.ndarray, rate: np.ndarray | None, dt: float) -> list[SourceTdoa]:
        """The messages of the hop on ``window`` (frame_length, 2) float32 [FS] at the tau
        rates ``rate`` (n,) [s/s] (None or non-finite entries: not known)."""
        n = len(self.tracks)
        rate = np.full(n, np.nan) if rate is None else np.asarray(rate, dtype=float)
        result = self.gcc.process(window, rate_hint(self.tracks, rate))
        return hop(self.tracks, [result], dt, rate, self.settings, self.profiles,
                   self.gcc.deflate if self.settings.cfg.joint_refinement else None)

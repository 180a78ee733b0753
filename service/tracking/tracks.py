"""One source's Kalman track on (tau, b) with tau_dot = u + b.

u [s/s] is the rate predicted from the commanded motion (tau_rate = J_tau u of the control loop,
0 when not given) and b [s/s] the rate the motion input does not explain (the whole rate when no
input is given). A GCC estimate averaged over a window and over past hops sees tau as it was
``lag`` seconds ago. The known part of that delay is compensated, z + lag u = tau + noise, so
the track refers to the last sample of the window. The unexplained rate b is left out on
purpose: in the measurement matrix (H = [1, -lag], lags up to ~0.3 s) it lets tau and b drift
together (measured: a source lost at RT60 300 ms); as a known correction z + lag b it turns
reverberant wander into drift when the array is still (measured: 99 % -> 86 % of hops at
RT60 300 ms without tau_rate). The front-end shortens its averaging when tracks move instead.

The maths is written with plain floats: for a 2x2 state this is ~10x faster than numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from service.messages import SourceTdoa, TrackState

if TYPE_CHECKING:
    from service.dsp.gcc_phat import GccResult
    from service.tracking.config import TrackerConfig


@dataclass
class Track:
    """Mutable Kalman state of one source (the tracker owns it; messages are built from it).

    tau [s], rate_bias b [s/s]; p00 [s^2], p01 [s^2/s], p11 [s^2/s^2]: covariance of (tau, b).
    coast_s : time since the last update [s]; confidence : of the last update, in [0, 1].
    """

    tau: float = 0.0
    rate_bias: float = 0.0
    p00: float = 1.0
    p01: float = 0.0
    p11: float = 1.0
    state: TrackState = TrackState.LOST
    started: bool = False
    coast_s: float = 0.0
    confidence: float = 0.0
    reach: float = 1.0

    def start(self, tau: float, tau_std: float, rate_std: float) -> None:
        """(Re)start at ``tau`` [s] with std ``tau_std`` [s] and zero rate of std ``rate_std``."""
        self.tau = max(-self.reach, min(self.reach, tau))
        self.rate_bias = 0.0
        self.p00, self.p01, self.p11 = tau_std * tau_std, 0.0, rate_std * rate_std
        self.started = True
        self.coast_s = 0.0

    def hold_still(self) -> None:
        """The array is commanded still (a given input rate of exactly 0) and this track got
        no measurement: static sources do not move, so it coasts with b = 0. Without this a
        track coasting through a hold drifted on the b it learnt while moving — b absorbs
        the motion prior's error, e.g. the desired distances in J_tau — onto another source
        (Fig. 4 run 76 at gamma 0.9 with L(s, ell*): 250 us in 2 s of HOLD, the identities
        swapped). A track with measurements keeps its b (they correct it): resetting every
        track's b and its variance lost three other Fig. 4 runs with L(s, ell)."""
        self.rate_bias = 0.0

    def predict(self, dt: float, u: float, rate_noise: float, tau_noise: float) -> None:
        """Propagate by ``dt`` [s] with input rate ``u`` [s/s] (white-acceleration noise)."""
        if not self.started or dt <= 0.0:
            return
        self.tau = max(-self.reach, min(self.reach, self.tau + dt * (u + self.rate_bias)))
        q = rate_noise * rate_noise
        p00 = self.p00 + 2 * dt * self.p01 + dt * dt * self.p11
        self.p00 = p00 + q * dt**3 / 3 + tau_noise * tau_noise * dt
        self.p01 = self.p01 + dt * self.p11 + q * dt * dt / 2
        self.p11 = self.p11 + q * dt
        self.coast_s += dt

    def innovation(self, z: float, lag: float, u: float, r: float) -> tuple[float, float]:
        """Innovation y [s] and its variance S [s^2] of a measurement z [s] of variance r."""
        y = z + lag * u - self.tau
        return y, self.p00 + r

    def update(self, z: float, lag: float, u: float, r: float, max_rate: float) -> None:
        """Kalman update with z [s] (variance r [s^2]) seen ``lag`` [s] in the past."""
        y, s = self.innovation(z, lag, u, r)
        k0 = self.p00 / s
        k1 = self.p01 / s
        self.tau = max(-self.reach, min(self.reach, self.tau + k0 * y))
        self.rate_bias = max(-max_rate, min(max_rate, self.rate_bias + k1 * y))
        self.p00 -= k0 * k0 * s
        self.p01 -= k0 * k1 * s
        self.p11 -= k1 * k1 * s
        self.coast_s = 0.0

    @property
    def std(self) -> float:
        """Standard deviation of tau [s]."""
        return math.sqrt(max(self.p00, 0.0))

    def message(self, confidence: float) -> SourceTdoa:
        """The per-source output; never NaN (a never-started track reports tau 0)."""
        tau = self.tau if math.isfinite(self.tau) else 0.0
        std = self.std
        std = std if math.isfinite(std) else self.reach
        conf = 0.0 if self.state is TrackState.LOST else min(1.0, max(0.0, confidence))
        return SourceTdoa(tau, std, conf, self.state)


def coast(track: Track, cfg: TrackerConfig, merged: bool, valid: bool) -> float:
    """A track that took no peak this hop: COASTING while its coast lasts ``lost_after_s``
    (``merged_lost_after_s`` when ``merged``, see ``merged_and_heard``), else LOST. Returns its
    confidence for the hop: the last one fading to 0 over ``lost_after_s``, 0 on a bad hop."""
    limit = max(cfg.lost_after_s, cfg.merged_lost_after_s) if merged else cfg.lost_after_s
    if track.started and track.coast_s <= limit and track.state is not TrackState.LOST:
        track.state = TrackState.COASTING
        fade = max(0.0, 1.0 - track.coast_s / cfg.lost_after_s)
        return track.confidence * fade if valid else 0.0
    track.state = TrackState.LOST
    return 0.0


def _near_a_live_track(tracks: list[Track], separation_s: float) -> list[bool]:
    """Per track: another live track is within ``separation_s`` [s] of its tau."""
    live = [j for j, t in enumerate(tracks) if t.started and t.state is not TrackState.LOST]
    return [
        any(j != i and abs(tracks[j].tau - t.tau) < separation_s for j in live)
        for i, t in enumerate(tracks)
    ]


def crowding(tracks: list[Track], separation_s: float, inflation: float) -> list[float]:
    """Measurement-variance factor per track: ``inflation`` when another live track is within
    ``separation_s`` [s], so near that the two sources' correlation peaks pull on each other;
    1 otherwise."""
    return [inflation if near else 1.0 for near in _near_a_live_track(tracks, separation_s)]


def merged_and_heard(
    tracks: list[Track],
    picks: Sequence[tuple[float, float, float] | None],
    result: GccResult,
    cfg: TrackerConfig,
    moving: Sequence[bool],
) -> list[bool] | None:
    """Per track: live, without a peak this hop, predicted within ``merge_separation_s`` [s]
    of another live track, a peak at least ``min_height`` high that near it, and ``moving``
    (its given tau rate is not 0).

    While the array moves, such a track coasts without becoming lost for up to
    ``merged_lost_after_s`` (its confidence has faded to 0 after ``lost_after_s``, so the servo
    counts it as missing): two sources that close give one merged peak that neither may take
    (its position is biased), and once lost after ``lost_after_s`` they re-acquired whatever
    free peak was nearest — in the bench's moving array two sources crossing, or meeting at
    end-fire, lost both tracks and one came back on a reflection or on a third source 200 us
    away. Held still they would stay merged for good (Fig. 4 run 17 then held throughout), so
    there the old rule stands. None when every track took a peak (the common case)."""
    if None not in picks:
        return None
    sep = cfg.merge_separation_s
    heard = [z for z, h in zip(result.taus.tolist(), result.heights.tolist(), strict=True)
             if h >= cfg.min_height]
    near = _near_a_live_track(tracks, sep)
    return [
        picks[i] is None and near[i] and moving[i] and t.started and t.state is not TrackState.LOST
        and any(abs(z - t.tau) < sep for z in heard)
        for i, t in enumerate(tracks)
    ]

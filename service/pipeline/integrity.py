"""The integrity monitor: per hop, whether the tracks can still be trusted to drive on.

Three tests, in the spirit of normalised-innovation gating (robot_localization) and receiver
autonomous integrity monitoring (GNSS RAIM), each naming the sources that fail it:

- **innovation**: each track's normalised innovation squared NIS = y^2 / S (``SourceTdoa.nis``,
  chi-square with 1 dof when the track follows its source) against the per-hop gate
  ``nis_gate`` (the 99 % point of chi-square(1): 6.63). One outlier hop is not a failure: a
  track fails when at least ``nis_count`` of its last ``window_hops`` updates exceed the gate.
  For independent hops the false-alarm probability per hop is the binomial tail
  P(>= m of W exceed | p = 0.01) (``innovation_false_alarm``); hops of an averaged GCC are
  correlated, so the measured rate is stated with the command that prints it (docs).
- **motion**: the tracks' tau changes over the last ``motion_window_s`` must be those of one
  planar motion of the pair. The motion prior predicts each change, the sum of the tau rates
  J_tau u dt fed to the tracker; the residual r (k,) [s] of the k tracks tracking at both ends
  has covariance C = diag(std_now^2 + std_then^2 + tau_wander_s^2) + J Sigma_q J^T, J (k, 3)
  the interaction matrix at the home and Sigma_q the uncertainty of the motion actually made
  (``slip_m_s`` and ``slip_rad_s`` per second of window plus ``motion_rel`` of the commanded
  displacement). r^T C^-1 r is chi-square with k dof; above its 1 - ``motion_false_alarm``
  point the test fails, and the source blamed is the largest normalised residual
  |(C^-1 r)_i| / sqrt((C^-1)_ii) (Baarda's w-test).
  A track that comes back to TRACKING (re-acquired after a loss, or the window's start not
  tracked) is tested alone against its last tau while tracking, moved by the motion prior
  since then, with the same covariance over that span and the chi-square(1) gate at
  ``motion_false_alarm`` (test ``reacquired``): a track re-acquired on a reflection or on
  another source lies far from where its source can be. It stays failed until its tau is
  back where its source can be. Only a hop the tracker is sure of (confidence at least
  ``anchor_confidence``) renews a track's anchor: a track that slid onto a reflection at a
  middling confidence, undetected, would otherwise make the anchor of its own return to the
  direct path, and fail it there for good.
- **signature**: the mean signature mismatch (``SourceTdoa.mismatch``, 1 - cosine between the
  band coherence of the peak a track took and its learned signature) over its last
  ``window_hops`` updates above ``mismatch_max``. Only with signatures (sources that the band
  profiles tell apart; white sources have none).

A failing source stays failed until it has passed every test for ``resume_s`` (hysteresis).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field
from scipy.special import bdtrc, chdtrc, chdtri

from service.messages import TdoaTracks, TrackState

FloatArray = npt.NDArray[np.float64]

INNOVATION, MOTION, REACQUIRED, SIGNATURE = "innovation", "motion", "reacquired", "signature"


class IntegrityConfig(BaseModel):
    """The integrity monitor's tests (``service.pipeline.integrity``)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    enabled: bool = Field(True, description="HOLD with reason 'integrity' when a test fails")
    window_hops: int = Field(10, ge=2, le=200, description="updates per track in the "
                             "innovation and signature windows [hops]")
    nis_gate: float = Field(6.63, gt=0, description="per-hop NIS gate [1] (6.63: the 99 % "
                            "point of chi-square with 1 dof)")
    nis_count: int = Field(5, ge=2, description="a track fails the innovation test when at "
                           "least this many updates of its window exceed the gate")
    motion_window_s: float = Field(0.5, gt=0, le=5, description="span of the motion test [s]")
    motion_false_alarm: float = Field(1e-4, gt=0, lt=0.5, description="false-alarm "
                                      "probability of one motion test under its model [1]")
    tau_wander_s: float = Field(12e-6, gt=0, description="std of a correct track's tau change "
                                "over the motion window beyond its own std: the wander of "
                                "reverberant peaks [s]")
    slip_m_s: float = Field(0.002, ge=0, description="std of the motion not commanded, per "
                            "second of window, each axis [m/s]")
    slip_rad_s: float = Field(0.005, ge=0, description="... of the rotation [rad/s]")
    motion_rel: float = Field(0.3, ge=0, description="std of the motion made relative to the "
                              "commanded displacement (latency, the law's distances) [1]")
    mismatch_max: float = Field(0.6, gt=0, le=1, description="a track fails the signature "
                                "test when its mean mismatch over the window exceeds this [1]")
    anchor_confidence: float = Field(0.9, ge=0, le=1, description="a track's hop renews its "
                                     "anchor for the reacquired test only with at least this "
                                     "confidence [1]")
    resume_s: float = Field(1.0, ge=0, description="a failed source resumes after passing "
                            "every test this long [s]")

    def innovation_false_alarm(self) -> float:
        """Per-hop false-alarm probability of one track's innovation test for independent
        chi-square(1) NIS values: P(at least ``nis_count`` of ``window_hops`` exceed the
        gate) [1]."""
        p = float(chdtrc(1, self.nis_gate))
        return float(bdtrc(self.nis_count - 1, self.window_hops, p))


@dataclass(frozen=True)
class IntegrityVerdict:
    """One hop's verdict: the sources (0-based) failing, with the tests each fails now (empty
    while a source only waits out its resume time)."""

    failed: tuple[int, ...]
    tests: tuple[tuple[str, ...], ...]

    @property
    def ok(self) -> bool:
        return not self.failed

    def detail(self) -> str:
        """'integrity: S2 (innovation, motion), S3 (resuming)' — sources 1-based."""
        parts = [f"S{i + 1} ({', '.join(t) if t else 'resuming'})"
                 for i, t in zip(self.failed, self.tests, strict=True)]
        return "integrity: " + ", ".join(parts)


PASS = IntegrityVerdict((), ())


class IntegrityMonitor:
    """The three tests over the hops of one run, for ``n`` sources; ``jacobian`` (n, 3)
    [s per m, s per rad] the interaction matrix J_tau at the home (mic frame, u = (v_x, v_y,
    omega))."""

    def __init__(self, config: IntegrityConfig, jacobian: npt.ArrayLike) -> None:
        self.config = config
        self._jacobian = np.asarray(jacobian, dtype=float)
        n = self._jacobian.shape[0]
        self._nis = [deque(maxlen=config.window_hops) for _ in range(n)]
        self._mismatch = [deque(maxlen=config.window_hops) for _ in range(n)]
        # per hop: time [s], taus (n,) [s], stds (n,) [s], tracking (n,), cumulative predicted
        # tau change (n,) [s], cumulative |commanded displacement| (3,) [m, m, rad]
        self._history: deque[tuple[float, FloatArray, FloatArray, npt.NDArray[np.bool_],
                                   FloatArray, FloatArray]] = deque()
        self._predicted = np.zeros(n)
        self._commanded = np.zeros(3)
        self._last_time: float | None = None
        self._failed_until = np.full(n, -math.inf)  # a failed source resumes at this time [s]
        # per track, its last hop tracking and trusted: time [s], tau [s], std [s], cumulative
        # predicted tau change (n,) [s] and |commanded displacement| (3,) then (None: never)
        self._anchor: list[tuple[float, float, float, FloatArray, FloatArray] | None] = \
            [None] * n
        self._was_tracking = np.zeros(n, dtype=bool)
        self._suspect = np.zeros(n, dtype=bool)
        self._gates = {k: float(chdtri(k, config.motion_false_alarm)) for k in range(1, n + 1)}
        self._slip = np.array([config.slip_m_s, config.slip_m_s, config.slip_rad_s])

    def check(self, tracks: TdoaTracks, tau_rate: FloatArray | None,
              u: FloatArray | None) -> IntegrityVerdict:
        """The verdict on hop ``tracks``, reached with the tau rates ``tau_rate`` (n,) [s/s]
        the tracker was given since the previous hop (None: none, the array commanded still)
        and the mic-frame velocity ``u`` (3,) [m/s, m/s, rad/s] commanded meanwhile (None:
        none)."""
        now = tracks.time_s
        dt = 0.0 if self._last_time is None else max(now - self._last_time, 0.0)
        self._last_time = now
        if tau_rate is not None:
            finite = tau_rate if np.isfinite(tau_rate).all() else np.nan_to_num(tau_rate)
            self._predicted = self._predicted + finite * dt
        if u is not None:
            self._commanded = self._commanded + np.abs(u) * dt
        failing: dict[int, list[str]] = {}
        for i, s in enumerate(tracks.sources):
            if s.nis >= 0:
                self._nis[i].append(s.nis)
            if s.mismatch >= 0:
                self._mismatch[i].append(s.mismatch)
            if s.state is not TrackState.TRACKING:
                continue
            if self._innovation_fails(i):
                failing.setdefault(i, []).append(INNOVATION)
            if self._signature_fails(i):
                failing.setdefault(i, []).append(SIGNATURE)
        blamed = self._motion_blames(tracks)
        if blamed is not None:
            failing.setdefault(blamed, []).append(MOTION)
        for i in self._returns_elsewhere(tracks):
            failing.setdefault(i, []).append(REACQUIRED)
        self._keep_anchors(tracks, failing)
        resume = self.config.resume_s
        for i in failing:
            self._failed_until[i] = now + resume
        held = [i for i in range(len(tracks.sources))
                if i in failing or now < self._failed_until[i] - 1e-9]
        if not held:
            return PASS
        return IntegrityVerdict(tuple(held), tuple(tuple(failing.get(i, ())) for i in held))

    def _returns_elsewhere(self, tracks: TdoaTracks) -> list[int]:
        """The tracks back to TRACKING (or suspect since) whose tau is not where their source
        can be: their anchor's tau moved by the motion prior since (``reacquired``)."""
        cfg, now, out = self.config, tracks.time_s, []
        for i, s in enumerate(tracks.sources):
            tracking = s.state is TrackState.TRACKING
            back = tracking and not self._was_tracking[i]
            self._was_tracking[i] = tracking
            anchor = self._anchor[i]
            if not tracking or anchor is None or not (back or self._suspect[i]):
                continue
            then, tau0, std0, predicted0, commanded0 = anchor
            span = now - then
            sigma_q = self._motion_sigma(span, self._commanded - commanded0)
            jac = self._jacobian[i]
            var = s.std_s ** 2 + std0 ** 2 + cfg.tau_wander_s ** 2 + float(jac ** 2 @ sigma_q ** 2)
            residual = s.tau_s - tau0 - (self._predicted[i] - predicted0[i])
            self._suspect[i] = residual * residual / var > self._gates[1]
            if self._suspect[i]:
                out.append(i)
        return out

    def _keep_anchors(self, tracks: TdoaTracks, failing: dict[int, list[str]]) -> None:
        """Each track tracking, sure (``anchor_confidence``) and failing no test is its
        source's anchor from now on; one that has none yet takes its tau as it stands (at the
        first hop, the identified one)."""
        sure = self.config.anchor_confidence
        for i, s in enumerate(tracks.sources):
            trusted = s.state is TrackState.TRACKING and s.confidence >= sure
            if (trusted and i not in failing) or self._anchor[i] is None:
                self._anchor[i] = (tracks.time_s, s.tau_s, s.std_s, self._predicted.copy(),
                                   self._commanded.copy())

    def _motion_sigma(self, span: float, moved: FloatArray) -> FloatArray:
        """Sigma_q (3,) [m, m, rad]: the uncertainty of the motion made over ``span`` [s] with
        the |commanded displacement| ``moved`` (3,) meanwhile."""
        return self._slip * span + self.config.motion_rel * moved

    def _innovation_fails(self, i: int) -> bool:
        gate = self.config.nis_gate
        return sum(v > gate for v in self._nis[i]) >= self.config.nis_count

    def _signature_fails(self, i: int) -> bool:
        values = self._mismatch[i]
        if len(values) < values.maxlen:  # type: ignore[operator]
            return False
        return sum(values) / len(values) > self.config.mismatch_max

    def _motion_blames(self, tracks: TdoaTracks) -> int | None:
        """The source blamed when the tau changes over the motion window fit no one planar
        motion, else None."""
        now, cfg = tracks.time_s, self.config
        taus = tracks.taus()
        stds = np.array([s.std_s for s in tracks.sources])
        tracking = np.array([s.state is TrackState.TRACKING for s in tracks.sources])
        history = self._history
        history.append((now, taus, stds, tracking, self._predicted.copy(),
                        self._commanded.copy()))
        while len(history) > 1 and history[1][0] <= now - cfg.motion_window_s + 1e-9:
            history.popleft()
        then, taus0, stds0, tracking0, predicted0, commanded0 = history[0]
        span = now - then
        if span < cfg.motion_window_s - 1e-9:
            return None
        rows = np.flatnonzero(tracking & tracking0)
        if rows.size == 0:
            return None
        residual = (taus - taus0 - (self._predicted - predicted0))[rows]
        sigma_q = self._motion_sigma(span, self._commanded - commanded0)
        jac = self._jacobian[rows]
        cov = np.diag(stds[rows] ** 2 + stds0[rows] ** 2 + cfg.tau_wander_s ** 2) + \
            (jac * sigma_q ** 2) @ jac.T
        weighted = np.linalg.solve(cov, residual)  # C^-1 r
        if float(residual @ weighted) <= self._gates[rows.size]:
            return None
        w = np.abs(weighted) / np.sqrt(np.diag(np.linalg.inv(cov)))
        return int(rows[int(np.argmax(w))])

"""The synchronous service pipeline: audio block -> tracker -> calibrated confidence
(``pipeline.confidence``) -> integrity monitor (``pipeline.integrity``) -> servo stage -> hop
results.

Driven in one thread by the threaded runner (daemon), by replay, and by the lockstep closed
loop. The identification phase follows a schedule in stream time: source k plays alone during
[k S, (k + 1) S) after the first sample, then all sources play together and servoing starts.
The commanded velocity of each hop goes back to the tracker as tau_dot = J_tau u before the
next hop, whatever the blocks: ``push`` cuts them at the hop ends.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from service.control.distance import DistanceEstimator
from service.control.features import TdoaFeatures
from service.messages import AudioBlock, TdoaTracks, TrackState, Twist2D
from service.pipeline.confidence import ConfidenceCalibrator
from service.pipeline.integrity import IntegrityMonitor
from service.pipeline.servo import ServoOutput, ServoStage
from service.pipeline.supervisor import HoldReason
from service.tracking import Identity, TdoaTracker
from service.tracking.identification import IdentificationError, SpacingError, check_same_sources
from service.tracking.phases import HopSegments, IdentificationPhases
from service.values import quick_init

# what the identification raises when the configuration contradicts the audio (a schedule that
# does not fit it, a slot with no source, a spacing the delays contradict, a home taught with
# other sources, nothing heard at all)
CONTRADICTIONS = (IdentificationError, SpacingError)
log = logging.getLogger("aural_servo.pipeline")


@quick_init  # built every hop
@dataclass(frozen=True)
class HopResult:
    """One hop: the tracks, the servo output, and the compute time of each stage [s]."""

    tracks: TdoaTracks
    servo: ServoOutput
    tracker_s: float
    servo_s: float
    identifying: int | None = None
    arrival_s: float = 0.0  # time.monotonic() when the block completing the hop arrived

    @property
    def twist(self) -> Twist2D:
        return self.servo.twist

    def status(self) -> dict[str, Any]:
        """Status body (JSON-ready); the bus codec adds the schema name and version."""
        command = self.servo.command
        diagnostics = command.diagnostics if command is not None else None
        return {
            "time_s": self.tracks.time_s,
            "state": self.servo.decision.state.value,
            "reason": self.servo.decision.reason.value,
            "detail": self.servo.detail,
            "identifying_source": self.identifying,
            "sources": [
                {
                    "tau_s": s.tau_s,
                    "std_s": s.std_s,
                    "confidence": s.confidence,
                    "state": s.state.value,
                }
                for s in self.tracks.sources
            ],
            "error_norm_s": diagnostics.error_norm if diagnostics else None,
            "rank": diagnostics.rank if diagnostics else None,
            "condition_number": diagnostics.condition_number if diagnostics else None,
            "twist": dict(
                zip(
                    ("linear_x", "linear_y", "angular_z"),
                    self.twist.as_array().tolist(),
                    strict=True,
                )
            ),
            "latency_ms": {"tracker": self.tracker_s * 1e3, "servo": self.servo_s * 1e3},
        }


class ServicePipeline:
    """block -> list[HopResult]; ``identify_seconds`` = None when the identity is already known
    (loaded into the tracker from the home file)."""

    def __init__(
        self,
        tracker: TdoaTracker,
        servo: ServoStage,
        identify_seconds: float | None,
        distance_estimator: DistanceEstimator | None = None,
        identify_gap_s: float = 0.0,
        taught: Identity | None = None,
        hold_on_contradiction: bool = False,
    ) -> None:
        """``taught``: the home's identity, which the sources identified now must match
        (``identification.check_same_sources``; None: not checked).
        ``hold_on_contradiction`` (the daemon): an identification that contradicts the
        configuration (``CONTRADICTIONS``) does not raise; every hop from then on holds with
        reason ``identification`` and the error in its detail, until the process is
        restarted with a configuration that fits (offline commands: False, the error ends
        them)."""
        self.tracker = tracker
        self.servo = servo
        self._phases = (
            None
            if identify_seconds is None
            else IdentificationPhases(tracker, identify_seconds, identify_gap_s)
        )
        self._segments = HopSegments.of(tracker) if self._phases is None else self._phases.segments
        self._taught = taught if self._phases is not None else None
        self._estimator = distance_estimator
        self._identifying: int | None = None
        self._hold_on_contradiction = hold_on_contradiction
        self.contradiction = ""  # why the identification was refused ("": it was not)
        self._tau_rate: np.ndarray | None = None
        self._last_u = np.zeros(3)
        self._last_time: float | None = None
        self._last_tracks: TdoaTracks | None = None
        calibration = servo.supervisor.config.confidence
        self._calibrator = ConfidenceCalibrator(calibration, tracker.n_sources) \
            if calibration.enabled else None
        checks = servo.supervisor.config.integrity
        self._integrity = IntegrityMonitor(checks, servo.law.interaction.desired_matrix) \
            if checks.enabled else None

    @property
    def identified(self) -> bool:
        return self._phases is None or self._phases.done

    def push(self, block: AudioBlock) -> list[HopResult]:
        """The hops that ``block`` completes. The block is cut at the hop ends
        (``HopSegments``), so each hop's command is fed back before the next hop and the
        identification phases follow the hop grid: the results do not depend on the block
        size."""
        pieces = self._segments.cut(block)
        if len(pieces) == 1:
            return self._push_piece(block)
        return [hop for piece in pieces for hop in self._push_piece(piece)]

    def _push_piece(self, block: AudioBlock) -> list[HopResult]:
        if self._phases is not None and not self.contradiction:
            try:
                self._identifying = self._phases.advance(block)
                if self._taught is not None and self._phases.done:
                    check_same_sources(self.tracker.identity_or_raise(), self._taught)
                    self._taught = None
            except CONTRADICTIONS as exc:
                if not self._hold_on_contradiction:
                    raise
                self._refuse(str(exc))
        started = time.perf_counter()
        rate = None if self._identifying is not None else self._tau_rate
        all_tracks = self.tracker.push(block, rate)
        if self._calibrator is not None:
            calibrator = self._calibrator
            all_tracks = [calibrator.calibrate(t, rate is not None) for t in all_tracks]
        tracker_s = (time.perf_counter() - started) / max(len(all_tracks), 1)
        if all_tracks:
            self._last_tracks = all_tracks[-1]
        return [self._servo(tracks, tracker_s, block.wall_time) for tracks in all_tracks]

    def _refuse(self, error: str) -> None:
        """Hold from now on: the identification contradicts the configuration."""
        self.contradiction = (f"{error}; holding: fix the configuration (identification, "
                              "microphones, home) and restart")
        self._identifying = None
        log.error("identification refused: %s", self.contradiction)

    def warm(self, next_block_frames: int) -> bool:
        """Run the last hop's computations again without changing any state, so that the next
        hop finds its code and data in the caches, when a block of ``next_block_frames``
        samples pushed next completes a hop (otherwise nothing: that block only fills the
        ring). Returns whether it did. The threaded runner calls it shortly before the next
        block is due; nothing else needs it."""
        if not self.tracker.hop_within(next_block_frames):
            return False
        self.tracker.warm()
        if self._last_tracks is not None and self.identified:
            self.servo.warm(self._last_tracks)
        return True

    def _servo(self, tracks: TdoaTracks, tracker_s: float, arrival_s: float) -> HopResult:
        started = time.perf_counter()
        if self.contradiction:  # no identity to trust: no tau is reported as confident
            tracks = replace(tracks, sources=tuple(replace(s, confidence=0.0)
                                                   for s in tracks.sources))
            out = self.servo.hold(tracks.time_s, HoldReason.IDENTIFICATION, self.contradiction)
        elif self._identifying is not None:
            out = self.servo.identifying(tracks.time_s)
        else:
            self._update_distances(tracks)
            tracks, out = self._checked_servo(tracks)
            self._tau_rate = out.tau_rate
            self._last_u = out.command.u if out.decision.may_move and out.command else np.zeros(3)
        servo_s = time.perf_counter() - started
        return HopResult(tracks, out, tracker_s, servo_s, self._identifying, arrival_s)

    def _checked_servo(self, tracks: TdoaTracks) -> tuple[TdoaTracks, ServoOutput]:
        """The servo stage's output, or HOLD ``integrity`` naming the sources while any fails
        the integrity monitor, given the tau rates and the velocity commanded since the last
        hop; the tracks as reported, the failing sources' confidence 0 (a track that fails
        its tests is not one to trust, whatever its peak's height)."""
        if self._integrity is not None:
            verdict = self._integrity.check(tracks, self._tau_rate, self._last_u)
            if not verdict.ok:
                sources = tuple(replace(s, confidence=0.0) if i in verdict.failed else s
                                for i, s in enumerate(tracks.sources))
                held = self.servo.hold(tracks.time_s, HoldReason.INTEGRITY, verdict.detail())
                return replace(tracks, sources=sources), held
        return tracks, self.servo.process(tracks)

    def _update_distances(self, tracks: TdoaTracks) -> None:
        if self._estimator is None:
            return
        dt = 0.0 if self._last_time is None else tracks.time_s - self._last_time
        self._last_time = tracks.time_s
        trusted = [s.state is TrackState.TRACKING for s in tracks.sources]
        max_tau = self.servo.law.max_tau
        try:
            features = TdoaFeatures.measured(tracks.taus(), max_tau, trusted=trusted)
        except ValueError:  # a tracked tau beyond end-fire: nothing to learn from this hop
            self._estimator.interrupt()
            return
        self._estimator.update(features, self._last_u, dt, trusted)

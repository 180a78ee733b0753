"""The servo stage: per-source TDOA tracks in, a supervised base-frame twist out.

It joins the control law (mic frame) and the supervisor; the law's step gives the command,
its twist in the base frame and the motion prior tau_dot = J_tau u that the tracker uses at
the next hop, all in one compiled call (``ServoLaw.step``). It never returns a non-finite
twist: whenever it cannot trust its features, the twist is zero and the reason says why.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from service.control.law import LawStep, ServoLaw
from service.errors import AuralServoError, ControlError
from service.kinematics import DriveModel, Mounting
from service.messages import FloatArray, TdoaTracks, TrackState, Twist2D, VelocityCommand
from service.pipeline.supervisor import (
    Decision,
    FeatureHealth,
    HoldReason,
    Supervisor,
)
from service.values import quick_init

DistanceProvider = Callable[[], FloatArray]


@quick_init  # built every hop
@dataclass(frozen=True)
class ServoOutput:
    """One hop's outcome: the decision, the base-frame twist (zero unless SERVOING), the law's
    command if it ran, and tau_rate (n,) [s/s] predicted for the next hop."""

    time_s: float
    decision: Decision
    twist: Twist2D
    command: VelocityCommand | None
    tau_rate: FloatArray
    detail: str = ""


class ServoStage:
    """TdoaTracks -> ServoOutput, synchronously."""

    def __init__(
        self,
        law: ServoLaw,
        supervisor: Supervisor,
        mounting: Mounting,
        base_model: DriveModel = DriveModel.HOLONOMIC,
        distance: DistanceProvider | None = None,
        fall_back_to_desired: bool = False,
    ) -> None:
        """``mounting`` and ``base_model`` are those of the law's DOF selection (its twist).
        ``fall_back_to_desired``: when the provider's distances (an online estimate) make the
        task ill-conditioned, use ell* for that hop instead of holding — holding would stop the
        robot, and an estimate learnt from motion would then never improve."""
        if law.dof.mounting != mounting or law.dof.model is not base_model:
            raise ControlError(
                f"the law drives a {law.dof.model.value} base mounted at {law.dof.mounting}, "
                f"the servo stage a {base_model.value} one at {mounting}")
        self.law = law
        self.supervisor = supervisor
        self.mounting = mounting
        self.base_model = base_model
        self._distance = distance
        self._fall_back = fall_back_to_desired
        n = law.n
        self._n_required = min(n, 3 if base_model is DriveModel.HOLONOMIC else 2)
        self._zero_rate = np.zeros(n)

    def distances(self) -> FloatArray:
        """Current distance estimates ell (n,) [m]: the provider's, else ell* of the law."""
        if self._distance is not None:
            return self._distance()
        return self.law.interaction.desired_distance

    def hold(self, time_s: float, reason: HoldReason, detail: str = "") -> ServoOutput:
        """Zero twist with a reason (no audio, identification, stop ...)."""
        decision = self.supervisor.hold(reason)
        return ServoOutput(time_s, decision, Twist2D.zero(time_s), None, self._zero_rate, detail)

    def identifying(self, time_s: float) -> ServoOutput:
        """Zero twist while the sources play alone in succession."""
        decision = self.supervisor.identifying()
        return ServoOutput(time_s, decision, Twist2D.zero(time_s), None, self._zero_rate)

    def warm(self, tracks: TdoaTracks) -> None:
        """The hop's computation again on ``tracks`` (the last hop's), changing no state: the
        next hop then finds its code in the caches. Tracks it cannot use are skipped."""
        _, weights, _ = self._usable(tracks)
        if any(w > 0.0 for w in weights):
            with contextlib.suppress(AuralServoError):  # the hop itself says why
                self._step(tracks, weights)

    def process(self, tracks: TdoaTracks) -> ServoOutput:
        now = tracks.time_s
        usable, weights, n_lost = self._usable(tracks)
        n_usable = sum(usable)
        if not self.supervisor.wants_command(n_usable, self._n_required):
            health = FeatureHealth(n_usable, self._n_required, n_lost, None, None)
            return self._held(now, self.supervisor.decide(health, now), None)
        try:
            step = self._step(tracks, weights)
        except AuralServoError as exc:
            return self.hold(now, HoldReason.CONTROL_ERROR, str(exc))
        command = step.command
        decision, detail = self._decide(now, command, usable, n_lost)
        if not decision.may_move:
            return self._held(now, decision, command)
        return ServoOutput(now, decision, step.twist, command, step.tau_rate, detail)

    def _step(self, tracks: TdoaTracks, weights: list[float]) -> LawStep:
        """The law's step on the tracks' tau, with their weights, at the provider's distances;
        with ``fall_back_to_desired``, again at ell* when that is better conditioned than an
        ill-conditioned task. Raises the law's or the provider's AuralServoError."""
        taus = [s.tau_s for s in tracks.sources]
        now = tracks.time_s
        step = self.law.step(taus, self.distances(), weights, now)
        condition = step.command.diagnostics.condition_number
        if self._fall_back and condition > self.supervisor.config.max_condition_number:
            retry = self.law.step(taus, self.law.interaction.desired_distance, weights, now)
            if retry.command.diagnostics.condition_number < condition:
                return retry
        return step

    def _decide(
        self, now: float, command: VelocityCommand, usable: list[bool], n_lost: int
    ) -> tuple[Decision, str]:
        """The supervisor's decision on the command's usable errors and condition number, and
        the detail of a partial task."""
        n_usable = sum(usable)
        errors = command.error.tolist()
        if n_usable < len(errors):
            errors = [e for e, ok in zip(errors, usable, strict=True) if ok]
        rms = math.sqrt(math.fsum([e * e for e in errors]) / len(errors))
        health = FeatureHealth(
            n_usable, self._n_required, n_lost, command.diagnostics.condition_number, rms
        )
        decision = self.supervisor.decide(health, now)
        detail = ""
        if decision.may_move and n_usable < self._n_required:
            missing = ", ".join(f"S{i + 1}" for i, ok in enumerate(usable) if not ok)
            detail = f"partial task: {n_usable} of {self._n_required} features ({missing} missing)"
        return decision, detail

    def _usable(self, tracks: TdoaTracks) -> tuple[list[bool], list[float], int]:
        """Per source whether it is usable (not lost, confident enough) and its weight (its
        confidence, 0 when not usable); the number of lost sources. One pass: per hop."""
        min_confidence = self.supervisor.config.min_confidence
        lost = TrackState.LOST
        usable, weights, n_lost = [], [], 0
        for s in tracks.sources:
            confidence = s.confidence
            if s.state is lost:
                n_lost += 1
                ok = False
            else:  # a confidence of 0 is a weight of 0: no part of the task
                ok = confidence >= min_confidence and confidence > 0
            usable.append(ok)
            weights.append(confidence if ok else 0.0)
        return usable, weights, n_lost

    def _held(
        self, now: float, decision: Decision, command: VelocityCommand | None
    ) -> ServoOutput:
        """A hop that does not move: zero twist, no motion prior."""
        return ServoOutput(now, decision, Twist2D.zero(now), command, self._zero_rate)

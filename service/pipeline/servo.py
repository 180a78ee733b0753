"""The servo stage: per-source TDOA tracks in, a supervised base-frame twist out.

It joins the control law (mic frame) and the supervisor, turns the command into a twist in the
base frame through the mounting, and returns the motion prior tau_dot = J_tau u that the
tracker uses at the next hop. It never returns a non-finite twist: whenever it cannot trust its
features, the twist is zero and the reason says why.

Per hop the arithmetic runs in one compiled call (``control.step.ServoStep``); the law's Python
API (features, ``compute_features``, ``predicted_tau_rate``, ``mic_to_base``) remains the
checked path, taken whenever that call leaves the inputs to it, and gives the same results.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from service.control.features import TdoaFeatures
from service.control.interaction import predicted_tau_rate
from service.control.law import ServoLaw
from service.control.step import ServoStep, StepResult
from service.errors import AuralServoError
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
        """``fall_back_to_desired``: when the provider's distances (an online estimate) make the
        task ill-conditioned, use ell* for that hop instead of holding — holding would stop the
        robot, and an estimate learnt from motion would then never improve."""
        self.law = law
        self.supervisor = supervisor
        self.mounting = mounting
        self.base_model = base_model
        self._distance = distance
        self._fall_back = fall_back_to_desired
        n = law.interaction.desired.n
        self._n_required = min(n, 3 if base_model is DriveModel.HOLONOMIC else 2)
        self._zero_rate = np.zeros(n)
        self._step = ServoStep(law, mounting, base_model)  # the hop in one compiled call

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
            self._compiled_step(tracks, weights)

    def process(self, tracks: TdoaTracks) -> ServoOutput:
        now = tracks.time_s
        usable_list, weights, n_lost = self._usable(tracks)
        n_usable = sum(usable_list)
        if not self.supervisor.wants_command(n_usable, self._n_required):
            health = FeatureHealth(n_usable, self._n_required, n_lost, None, None)
            return self._output(now, self.supervisor.decide(health, now), None)
        step, distance = self._compiled_step(tracks, weights)
        limit = self.supervisor.config.max_condition_number
        if step is None or (self._fall_back and step.command.diagnostics.condition_number > limit):
            # refused inputs, a command the law refuses, or a retry on ell*: the checked path
            # (numpy and Python) raises, holds or retries with its own messages
            return self._checked_process(tracks, usable_list, weights, n_lost, distance)
        command = step.command
        decision, detail = self._decide(now, command, usable_list, n_lost)
        if not decision.may_move:
            return ServoOutput(now, decision, Twist2D.zero(now), command, self._zero_rate)
        twist = Twist2D(step.linear_x, step.linear_y, step.angular_z, now)
        return ServoOutput(now, decision, twist, command, step.tau_rate, detail)

    def _compiled_step(
        self, tracks: TdoaTracks, weights: list[float]
    ) -> tuple[StepResult | None, FloatArray | None]:
        """(the hop through ``ServoStep``, None when it leaves the hop to the checked path;
        the distances it used, None when the provider raised: the checked path asks again,
        after the features, as it always did)."""
        try:
            distance = self.distances()
        except AuralServoError:
            return None, None
        taus = [s.tau_s for s in tracks.sources]
        return self._step.run(taus, weights, distance, tracks.time_s), distance

    def _checked_process(
        self,
        tracks: TdoaTracks,
        usable_list: list[bool],
        weights: list[float],
        n_lost: int,
        distance: FloatArray | None,
    ) -> ServoOutput:
        """``process`` through the law's Python API: features, ``compute_features``,
        ``predicted_tau_rate``, ``mic_to_base``, each checking its inputs. ``distance``: the
        provider's at this hop, None to ask it (after the features, which may refuse)."""
        now = tracks.time_s
        try:
            features = self.law.features(self._feature_taus(tracks, usable_list, sum(usable_list)))
            if distance is None:
                distance = self.distances()
            command = self.law.compute_features(features, distance, weights, stamp=now)
            limit = self.supervisor.config.max_condition_number
            if self._fall_back and command.diagnostics.condition_number > limit:
                desired = self.law.interaction.desired_distance
                retry = self.law.compute_features(features, desired, weights, stamp=now)
                if retry.diagnostics.condition_number < command.diagnostics.condition_number:
                    command, distance = retry, desired
        except AuralServoError as exc:
            return self.hold(now, HoldReason.CONTROL_ERROR, str(exc))
        decision, detail = self._decide(now, command, usable_list, n_lost)
        return self._output(now, decision, command, features, distance, detail)

    def _decide(
        self, now: float, command: VelocityCommand, usable_list: list[bool], n_lost: int
    ) -> tuple[Decision, str]:
        """The supervisor's decision on the command's usable errors and condition number, and
        the detail of a partial task."""
        n_usable = sum(usable_list)
        errors = command.error.tolist()
        if n_usable < len(errors):
            errors = [e for e, ok in zip(errors, usable_list, strict=True) if ok]
        rms = math.sqrt(math.fsum([e * e for e in errors]) / len(errors))
        health = FeatureHealth(
            n_usable, self._n_required, n_lost, command.diagnostics.condition_number, rms
        )
        decision = self.supervisor.decide(health, now)
        detail = ""
        if decision.may_move and n_usable < self._n_required:
            missing = ", ".join(f"S{i + 1}" for i, ok in enumerate(usable_list) if not ok)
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

    def _feature_taus(self, tracks: TdoaTracks, usable: list[bool], n_usable: int) -> FloatArray:
        """Measured tau (n,) [s]; an untrusted track's (weight 0: it only gets its motion
        prior from it) clamped to [-A, A] (``untrusted_clamped``)."""
        taus = tracks.taus()
        if n_usable < len(usable):
            untrusted_clamped(taus, usable, self.law.max_tau)
        return taus

    def _output(
        self,
        now: float,
        decision: Decision,
        command: VelocityCommand | None,
        features: TdoaFeatures | None = None,
        distance: FloatArray | None = None,
        detail: str = "",
    ) -> ServoOutput:
        if not decision.may_move or command is None or features is None:
            return ServoOutput(now, decision, Twist2D.zero(now), command, self._zero_rate)
        twist = self.mounting.mic_to_base(command.u, stamp=now)
        if self.base_model is DriveModel.UNICYCLE:
            twist = Twist2D(twist.linear_x, 0.0, twist.angular_z, now)
        if not twist.is_finite():
            return self.hold(now, HoldReason.CONTROL_ERROR, "non-finite command")
        rate = predicted_tau_rate(features, distance, command.u)
        return ServoOutput(now, decision, twist, command, rate, detail)


def untrusted_clamped(taus: FloatArray, trusted: list[bool], max_tau: float) -> FloatArray:
    """``taus`` (n,) [s] with the untrusted entries clamped to [-A, A] in place: a coasting
    track may drift up to A + the search margin, beyond what a feature accepts."""
    for i, ok in enumerate(trusted):
        if not ok:
            taus[i] = min(max(float(taus[i]), -max_tau), max_tau)
    return taus

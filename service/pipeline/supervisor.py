"""The supervisor: decides, hop by hop, whether the robot may move.

States: IDENTIFYING (sources playing in succession), SERVOING, HOLD (a feature is lost, the
confidence is too low, a track failed the integrity monitor (``pipeline.integrity``), the
identification contradicts the configuration, the task is ill-conditioned, the audio failed,
or the law refused ->
zero twist, with the reason; one feature short, after ``partial_after_s`` the others servo
for up to ``partial_task_s``), CONVERGED (error under a threshold for a while -> zero twist),
FAULT (the source ended or cannot be reopened -> zero twist until the process exits).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, Field

from service.pipeline.confidence import ConfidenceConfig
from service.pipeline.integrity import IntegrityConfig
from service.values import quick_init


class ServoState(enum.Enum):
    IDENTIFYING = "identifying"
    SERVOING = "servoing"
    HOLD = "hold"
    CONVERGED = "converged"
    FAULT = "fault"


class HoldReason(enum.Enum):
    """Why the twist is zero."""

    NONE = "none"
    IDENTIFYING = "identifying"
    NO_AUDIO = "no_audio"
    FEATURE_LOST = "feature_lost"
    LOW_CONFIDENCE = "low_confidence"
    ILL_CONDITIONED = "ill_conditioned"
    CONTROL_ERROR = "control_error"
    CONVERGED = "converged"
    END_OF_STREAM = "end_of_stream"
    SOURCE_FAILED = "source_failed"
    PIPELINE_FAILED = "pipeline_failed"  # a stage raised an error the daemon cannot hold on
    IDENTIFICATION = "identification"  # the configuration contradicts the audio (the detail
    # says what to fix): the daemon holds until it is restarted with another
    INTEGRITY = "integrity"  # a track failed the integrity monitor (the detail names it)
    STOPPED = "stopped"


class SupervisorConfig(BaseModel):
    """When the supervisor lets the robot move, and how fast the twist is published."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    min_confidence: float = Field(
        0.3, ge=0, le=1, description="a feature under this tracker confidence is not trusted [1]"
    )
    max_condition_number: float = Field(
        200.0, gt=1, description="HOLD above this condition number of the normalised task [1]"
    )
    converged_error_s: float = Field(
        4e-6, gt=0, description="CONVERGED when the RMS of tau - tau* stays under this [s]"
    )
    converged_hold_s: float = Field(1.0, ge=0, description="...for at least this long [s]")
    resume_factor: float = Field(
        3.0, ge=1, description="leave CONVERGED when the RMS error exceeds this x threshold [1]"
    )
    partial_after_s: float = Field(
        1.0,
        ge=0,
        description="when one of the features the DOF need is lost or untrusted, hold this "
        "long first: a still array lets its track come back on the direct path [s]",
    )
    partial_task_s: float = Field(
        2.0,
        ge=0,
        description="... then, if it is still missing, servo on the others for up to this long "
        "before holding again: the minimum-norm motion that reduces their errors moves the "
        "robot off a pose where a loud source masks a weak one, and the missing track coasts "
        "on the motion prior meanwhile [s]; 0 never servoes without every feature",
    )
    audio_timeout_s: float = Field(
        0.2,
        gt=0,
        le=5.0,
        description="HOLD when no hop arrived for this long: a zero twist goes out this long "
        "after the last hop [s]; at least two hops (tdoa.gcc.hop), at most 5 s",
    )
    publish_rate_hz: float = Field(
        20.0, gt=0, le=1000, description="twist publication rate, zeros included [Hz]"
    )
    integrity: IntegrityConfig = Field(
        IntegrityConfig(), description="the integrity monitor's tests (pipeline.integrity)"
    )
    confidence: ConfidenceConfig = Field(
        ConfidenceConfig(), description="the calibration of the reported confidence "
        "(pipeline.confidence)"
    )
    warm_lead_s: float = Field(
        0.002,
        ge=0,
        le=0.02,
        description="this long before the next block is due, the runner recomputes the last hop "
        "(no state changes) so that the next one finds its code and data in the caches [s]; "
        "0 never does",
    )


@quick_init  # built every hop
@dataclass(frozen=True)
class FeatureHealth:
    """What the servo stage saw at one hop: usable features, required count, condition."""

    n_usable: int
    n_required: int
    n_lost: int
    condition_number: float | None
    rms_error_s: float | None


@dataclass(frozen=True)
class Decision:
    state: ServoState
    reason: HoldReason

    @property
    def may_move(self) -> bool:
        return self.state is ServoState.SERVOING


# each decision the supervisor can make, made once: it returns one per hop, and building a
# frozen dataclass costs more than looking it up
_DECISIONS = {
    (state, reason): Decision(state, reason) for state in ServoState for reason in HoldReason
}

_EPS_S = 1e-9  # hop times are sums of floats: 1.5 - 1.3 < 0.2


@dataclass
class PartialTaskClock:
    """When a task one feature short may servo: from ``after_s`` to ``after_s + task_s`` [s]
    after the first hop one short. The episode ends only once the full task has been back for
    ``after_s`` and more than one hop: a feature that flickers back for a hop does not buy
    another ``task_s``."""

    after_s: float
    task_s: float
    short_since: float | None = None
    full_since: float | None = None

    def tick_full(self, now: float) -> None:
        """A hop with every feature: the streak that ends the episode grows."""
        if self.full_since is None:
            self.full_since = now
        if now > self.full_since and now - self.full_since >= self.after_s - _EPS_S:
            self.short_since = None

    def interrupted(self) -> None:
        """A hop that is neither the full task nor a partial one (held for any reason)."""
        self.full_since = None

    def tick_short(self, now: float) -> bool:
        """A hop one feature short (the episode starts if it had not): is the window open?"""
        self.full_since = None
        if self.short_since is None:
            self.short_since = now
        short_for = now - self.short_since
        return self.after_s - _EPS_S <= short_for <= self.after_s + self.task_s + _EPS_S


class Supervisor:
    """Explicit state machine over hop times [s] (stream or monotonic clock, one per instance).

    A *partial task* (at least two features, one short of what the DOF need) holds for
    ``partial_after_s``, then servoes on the features there are for at most
    ``partial_task_s``, then holds (``PartialTaskClock``). It never counts towards CONVERGED.
    A CONVERGED robot that loses features (any number, one trusted feature left at least)
    stays CONVERGED while the errors of those it has stay within the resume threshold."""

    def __init__(self, config: SupervisorConfig) -> None:
        self.config = config
        self.state = ServoState.IDENTIFYING
        self._below_since: float | None = None
        self._partial = PartialTaskClock(config.partial_after_s, config.partial_task_s)

    def allows_partial(self, n_usable: int, n_required: int) -> bool:
        """Whether ``n_usable`` features (of ``n_required``) may make a partial task: two at
        least (one constraint for two or three DOF is not a task worth driving)."""
        return (
            self.config.partial_task_s > 0
            and n_usable >= 2
            and n_usable == n_required - 1
            and self.state is not ServoState.FAULT
        )

    def fault(self, reason: HoldReason) -> Decision:
        self.state = ServoState.FAULT
        return _DECISIONS[self.state, reason]

    def identifying(self) -> Decision:
        self.state = ServoState.IDENTIFYING
        return _DECISIONS[self.state, HoldReason.IDENTIFYING]

    def hold(self, reason: HoldReason) -> Decision:
        if self.state is not ServoState.FAULT:
            self.state = ServoState.HOLD
        self._below_since = None
        self._partial.interrupted()
        return _DECISIONS[self.state, reason]

    def wants_command(self, n_usable: int, n_required: int) -> bool:
        """Whether the law's command (its errors, rank and condition) on ``n_usable`` features
        can matter to the next decision: the full task, a partial one, or a CONVERGED robot
        checking the errors of the features it still has."""
        return (
            n_usable >= n_required
            or self.allows_partial(n_usable, n_required)
            or (self.state is ServoState.CONVERGED and n_usable >= 1)
        )

    def decide(self, health: FeatureHealth, now: float) -> Decision:
        """Decision for one hop at time ``now`` [s], given the health of its features."""
        if self.state is ServoState.FAULT:
            return _DECISIONS[self.state, HoldReason.SOURCE_FAILED]
        short = health.n_usable < health.n_required
        if short:
            early = self._short_of_a_feature(health, now)
            if early is not None:
                return early
        else:
            self._partial.tick_full(now)
        cond = health.condition_number
        if cond is None or health.rms_error_s is None:
            return self.hold(HoldReason.CONTROL_ERROR)
        if cond > self.config.max_condition_number:
            return self.hold(HoldReason.ILL_CONDITIONED)
        if short:  # SERVOING on the features there are; never the start of CONVERGED
            self._below_since = None
            self.state = ServoState.SERVOING
            return _DECISIONS[self.state, HoldReason.NONE]
        return self._converged_or_servoing(health.rms_error_s, now)

    def _short_of_a_feature(self, health: FeatureHealth, now: float) -> Decision | None:
        """HOLD, CONVERGED kept, or None when the partial task may go on to the checks."""
        reason = HoldReason.FEATURE_LOST if health.n_lost > 0 else HoldReason.LOW_CONFIDENCE
        partial = self.allows_partial(health.n_usable, health.n_required)
        window_open = self._partial.tick_short(now) if partial else False
        resume = self.config.resume_factor * self.config.converged_error_s
        rms = health.rms_error_s
        if self.state is ServoState.CONVERGED and rms is not None and rms <= resume:
            if not partial:
                self._partial.interrupted()
            return _DECISIONS[self.state, HoldReason.CONVERGED]
        return None if window_open else self.hold(reason)

    def _converged_or_servoing(self, rms_error: float, now: float) -> Decision:
        threshold = self.config.converged_error_s
        resume = self.config.resume_factor * threshold
        if self.state is ServoState.CONVERGED and rms_error <= resume:
            return _DECISIONS[self.state, HoldReason.CONVERGED]
        if rms_error <= threshold:
            if self._below_since is None:
                self._below_since = now
            if now - self._below_since >= self.config.converged_hold_s:
                self.state = ServoState.CONVERGED
                return _DECISIONS[self.state, HoldReason.CONVERGED]
        else:
            self._below_since = None
        self.state = ServoState.SERVOING
        return _DECISIONS[self.state, HoldReason.NONE]

"""Servo stage and supervisor driven synchronously with tracks built from known geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.control.analysis import circumscribed_circle
from service.control.config import ControlConfig
from service.control.interaction import InteractionStrategy
from service.control.law import DofSelection, ServoLaw
from service.errors import ControlError
from service.geometry import MicPair, directions_and_distances, ideal_tau
from service.kinematics import DriveModel, Mounting
from service.messages import Pose2D, SourceTdoa, TdoaTracks, TrackState
from service.pipeline.servo import ServoStage
from service.pipeline.supervisor import (
    HoldReason,
    PartialTaskClock,
    ServoState,
    Supervisor,
    SupervisorConfig,
)
from service.scene import DEFAULT_SCENE

MICS = MicPair(0.2)
SOURCES = DEFAULT_SCENE.source_array()
HOME = DEFAULT_SCENE.home.to_pose()


def make_stage(control: ControlConfig | None = None, distance=None, **supervisor) -> ServoStage:
    _, ell_star = directions_and_distances(HOME, SOURCES)
    tau_star = ideal_tau(HOME, SOURCES, MICS)
    law = ServoLaw.for_home(control or ControlConfig(), tau_star, MICS.max_tau, ell_star)
    return ServoStage(
        law, Supervisor(SupervisorConfig(**supervisor)), Mounting(), distance=distance
    )


def tracks_at(pose: Pose2D, t: float, confidence=(0.9, 0.9, 0.9), states=None) -> TdoaTracks:
    taus = ideal_tau(pose, SOURCES, MICS)
    states = states or [TrackState.TRACKING] * 3
    sources = tuple(
        SourceTdoa(float(tau), 2e-6, c, s)
        for tau, c, s in zip(taus, confidence, states, strict=True)
    )
    return TdoaTracks(int(t * 16000), t, sources)


def test_servoing_away_from_home_gives_a_finite_moving_twist_and_a_motion_prior() -> None:
    out = make_stage().process(tracks_at(DEFAULT_SCENE.start.to_pose(), 1.0))
    assert out.decision.state is ServoState.SERVOING
    assert out.twist.is_finite() and np.linalg.norm(out.twist.as_array()) > 0.01
    assert out.tau_rate.shape == (3,) and np.all(np.isfinite(out.tau_rate))
    assert np.any(out.tau_rate != 0)


S2_LOST = [TrackState.TRACKING, TrackState.LOST, TrackState.TRACKING]


def test_a_lost_feature_holds_with_a_zero_twist_without_a_partial_task() -> None:
    out = make_stage(partial_task_s=0.0).process(
        tracks_at(DEFAULT_SCENE.start.to_pose(), 1.0, (0.9, 0.0, 0.9), S2_LOST)
    )
    assert out.decision.state is ServoState.HOLD
    assert out.decision.reason is HoldReason.FEATURE_LOST
    assert np.array_equal(out.twist.as_array(), np.zeros(3))


def test_two_lost_features_of_three_hold_at_once() -> None:
    states = [TrackState.TRACKING, TrackState.LOST, TrackState.LOST]
    out = make_stage().process(
        tracks_at(DEFAULT_SCENE.start.to_pose(), 1.0, (0.9, 0.0, 0.0), states)
    )
    assert out.decision.reason is HoldReason.FEATURE_LOST
    assert np.array_equal(out.twist.as_array(), np.zeros(3))


def test_one_lost_feature_holds_then_servoes_on_the_others_then_holds() -> None:
    """The partial task: held for ``partial_after_s`` (a still array lets the track come
    back), then the two trusted features' errors decrease under the command (their predicted
    rates oppose them) while the lost one takes no part; after ``partial_task_s`` of it the
    stage holds, and the clock restarts once every feature is back."""
    stage = make_stage(partial_after_s=0.2, partial_task_s=0.5)
    start = DEFAULT_SCENE.start.to_pose()

    def s2_lost_at(t: float):
        return stage.process(tracks_at(start, t, (0.9, 0.0, 0.9), S2_LOST))

    first = s2_lost_at(1.0)
    assert first.decision.reason is HoldReason.FEATURE_LOST
    assert np.array_equal(first.twist.as_array(), np.zeros(3))
    moving = s2_lost_at(1.25)
    assert moving.decision.state is ServoState.SERVOING
    assert moving.detail == "partial task: 2 of 3 features (S2 missing)"
    assert moving.command is not None and moving.command.diagnostics.rank == 2
    assert moving.command.diagnostics.condition_number < 200
    trusted = [0, 2]
    assert np.all(moving.tau_rate[trusted] * moving.command.error[trusted] < 0)
    assert moving.twist.is_finite() and np.linalg.norm(moving.twist.as_array()) > 0.01
    assert s2_lost_at(1.65).decision.state is ServoState.SERVOING
    held = s2_lost_at(1.8)
    assert held.decision.reason is HoldReason.FEATURE_LOST
    assert np.array_equal(held.twist.as_array(), np.zeros(3))
    assert stage.process(tracks_at(start, 1.9)).detail == ""  # all back: the full task
    assert s2_lost_at(2.0).decision.reason is HoldReason.FEATURE_LOST  # one hop back buys none
    assert s2_lost_at(2.25).decision.reason is HoldReason.FEATURE_LOST
    for t in (2.3, 2.4, 2.55):  # back for partial_after_s: the episode is over
        assert stage.process(tracks_at(start, t)).decision.state is ServoState.SERVOING
    assert s2_lost_at(2.6).decision.reason is HoldReason.FEATURE_LOST  # a new one: hold first
    assert s2_lost_at(2.85).detail.startswith("partial task")


def test_a_low_confidence_feature_also_gives_a_partial_task() -> None:
    start = DEFAULT_SCENE.start.to_pose()
    out = make_stage(partial_after_s=0.0).process(tracks_at(start, 1.0, (0.9, 0.1, 0.9)))
    assert out.decision.state is ServoState.SERVOING and "S2 missing" in out.detail
    held = make_stage(partial_task_s=0.0).process(tracks_at(start, 1.0, (0.9, 0.1, 0.9)))
    assert held.decision.reason is HoldReason.LOW_CONFIDENCE
    assert np.array_equal(held.twist.as_array(), np.zeros(3))


def test_a_partial_task_never_converges() -> None:
    stage = make_stage(converged_hold_s=0.2, partial_after_s=0.0, partial_task_s=5.0)
    at_home_s2_lost = [
        stage.process(tracks_at(HOME, 0.1 * k, (0.9, 0.0, 0.9), S2_LOST)).decision.state
        for k in range(10)
    ]
    assert set(at_home_s2_lost) == {ServoState.SERVOING}


def test_a_converged_robot_that_loses_a_feature_stays_converged_and_still() -> None:
    stage = make_stage(converged_hold_s=0.2)  # the default partial task: 1 s, then 2 s
    states = [stage.process(tracks_at(HOME, 0.1 * k)).decision.state for k in range(5)]
    assert states[-1] is ServoState.CONVERGED
    for k in range(60):  # 6 s without S2, longer than the hold and the partial task
        out = stage.process(tracks_at(HOME, 1.0 + 0.1 * k, (0.9, 0.0, 0.9), S2_LOST))
        assert out.decision.state is ServoState.CONVERGED
        assert np.array_equal(out.twist.as_array(), np.zeros(3))
    pushed = stage.process(tracks_at(DEFAULT_SCENE.start.to_pose(), 7.0, (0.9, 0.0, 0.9), S2_LOST))
    assert pushed.decision.state is not ServoState.CONVERGED  # far away: the errors say so


def test_a_feature_of_confidence_zero_is_missing_even_with_no_confidence_floor() -> None:
    """min_confidence = 0 must not make a coasting track (confidence 0, weight 0) count as a
    feature: the task would be two features wide without the partial task's limits."""
    stage = make_stage(min_confidence=0.0, partial_task_s=0.0)
    coasting = [TrackState.TRACKING, TrackState.COASTING, TrackState.TRACKING]
    out = stage.process(tracks_at(DEFAULT_SCENE.start.to_pose(), 1.0, (0.9, 0.0, 0.9), coasting))
    assert out.decision.reason is HoldReason.LOW_CONFIDENCE
    assert np.array_equal(out.twist.as_array(), np.zeros(3))


def test_ill_conditioned_task_on_the_singular_circle_holds() -> None:
    centre, radius = circumscribed_circle(SOURCES)
    point = centre + radius * np.array([math.cos(-1.9), math.sin(-1.9)])
    pose = Pose2D(point[0], point[1], 0.3)
    true_distance = directions_and_distances(pose, SOURCES)[1]
    stage = make_stage(ControlConfig(strategy=InteractionStrategy.CURRENT), lambda: true_distance)
    out = stage.process(tracks_at(pose, 1.0))
    assert out.decision.reason is HoldReason.ILL_CONDITIONED
    assert np.array_equal(out.twist.as_array(), np.zeros(3))


def test_converged_after_staying_at_home_then_resumes_when_pushed_away() -> None:
    stage = make_stage(converged_hold_s=0.5)
    states = [stage.process(tracks_at(HOME, 0.1 * k)).decision.state for k in range(8)]
    assert states[0] is ServoState.SERVOING and states[-1] is ServoState.CONVERGED
    out = stage.process(tracks_at(DEFAULT_SCENE.start.to_pose(), 1.0))
    assert out.decision.state is ServoState.SERVOING


@pytest.mark.parametrize("bad", [math.nan, math.inf, 2e-3])
def test_impossible_tau_holds_never_non_finite(bad: float) -> None:
    tracks = tracks_at(DEFAULT_SCENE.start.to_pose(), 1.0)
    broken = (SourceTdoa(bad, 1e-6, 0.9, TrackState.TRACKING), *tracks.sources[1:])
    out = make_stage().process(TdoaTracks(tracks.sample_index, tracks.time_s, broken))
    assert out.decision.reason is HoldReason.CONTROL_ERROR
    assert out.twist.is_finite() and np.array_equal(out.twist.as_array(), np.zeros(3))


def test_an_ill_conditioned_online_estimate_falls_back_to_the_desired_distances() -> None:
    """Distances far too large flatten J_tau (ill-conditioned): without the fall-back the stage
    holds (and an estimator that learns from motion would never recover); with it, it servoes
    on ell* for that hop."""
    far = np.full(3, 1e3)
    control = ControlConfig(strategy=InteractionStrategy.CURRENT)
    start = DEFAULT_SCENE.start.to_pose()
    held = make_stage(control, lambda: far).process(tracks_at(start, 1.0))
    assert held.decision.reason is HoldReason.ILL_CONDITIONED
    _, ell_star = directions_and_distances(HOME, SOURCES)
    tau_star = ideal_tau(HOME, SOURCES, MICS)
    law = ServoLaw.for_home(control, tau_star, MICS.max_tau, ell_star)
    stage = ServoStage(
        law,
        Supervisor(SupervisorConfig()),
        Mounting(),
        distance=lambda: far,
        fall_back_to_desired=True,
    )
    out = stage.process(tracks_at(start, 1.0))
    assert out.decision.state is ServoState.SERVOING
    assert out.command.diagnostics.condition_number < 200


def test_a_converged_robot_stays_converged_with_two_features_lost_or_no_partial_task() -> None:
    cases = ((make_stage(converged_hold_s=0.2), 2),
             (make_stage(converged_hold_s=0.2, partial_task_s=0.0), 1))
    for stage, lost in cases:
        for k in range(5):
            stage.process(tracks_at(HOME, 0.1 * k))
        tracking, gone = [TrackState.TRACKING], [TrackState.LOST]
        states = tracking + gone * lost + tracking * (2 - lost)
        conf = tuple(0.0 if s is TrackState.LOST else 0.9 for s in states)
        for k in range(30):
            out = stage.process(tracks_at(HOME, 1.0 + 0.1 * k, conf, states))
            assert out.decision.state is ServoState.CONVERGED
            assert np.array_equal(out.twist.as_array(), np.zeros(3))


def test_a_stage_refuses_a_law_for_another_drive_or_mounting() -> None:
    law = make_stage().law  # holonomic, default mounting
    with pytest.raises(ControlError, match="drives a holonomic base"):
        ServoStage(law, Supervisor(SupervisorConfig()), Mounting(), DriveModel.UNICYCLE)
    with pytest.raises(ControlError, match="mounted at"):
        ServoStage(law, Supervisor(SupervisorConfig()), Mounting(offset_x=0.1))


def test_one_feature_never_drives_a_unicycle() -> None:
    """Three sources, a unicycle (2 DOF): two lost leave one feature, not a task."""
    _, ell_star = directions_and_distances(HOME, SOURCES)
    law = ServoLaw.for_home(ControlConfig(), ideal_tau(HOME, SOURCES, MICS), MICS.max_tau, ell_star,
                            DofSelection.for_base(DriveModel.UNICYCLE))
    stage = ServoStage(law, Supervisor(SupervisorConfig(partial_after_s=0.0)), Mounting(),
                       DriveModel.UNICYCLE)
    states = [TrackState.TRACKING, TrackState.LOST, TrackState.LOST]
    for k in range(10):
        out = stage.process(tracks_at(DEFAULT_SCENE.start.to_pose(), 0.1 * k, (0.9, 0, 0), states))
        assert out.decision.reason is HoldReason.FEATURE_LOST
        assert np.array_equal(out.twist.as_array(), np.zeros(3))


def test_a_lost_track_beyond_end_fire_still_leaves_a_partial_task() -> None:
    """A coasting track may drift to A + the search margin; clamped, it only feeds its own
    motion prior and the two others still servo."""
    stage = make_stage(partial_after_s=0.0)
    tracks = tracks_at(DEFAULT_SCENE.start.to_pose(), 1.0, (0.9, 0.0, 0.9), S2_LOST)
    beyond = SourceTdoa(-1.3 * MICS.max_tau, 5e-5, 0.0, TrackState.LOST)
    out = stage.process(TdoaTracks(tracks.sample_index, 1.0, (tracks.sources[0], beyond,
                                                             tracks.sources[2])))
    assert out.decision.state is ServoState.SERVOING and out.detail.startswith("partial task")
    assert np.isfinite(out.tau_rate).all()


def test_partial_task_clock() -> None:
    clock = PartialTaskClock(after_s=0.2, task_s=0.5)
    assert not clock.tick_short(1.0) and clock.tick_short(1.2) and clock.tick_short(1.7)
    assert not clock.tick_short(1.75)
    clock.tick_full(1.8)
    clock.interrupted()  # a hold between full hops: the streak starts again
    clock.tick_full(2.0)
    assert clock.short_since is not None  # 0.2 s since 1.8, but not in a row
    assert not clock.tick_short(2.05)  # one short again: the streak ends, the window is shut
    clock.tick_full(2.1)
    clock.tick_full(2.25)
    assert clock.short_since is not None  # 0.2 s since 2.05's short hop: still the episode
    clock.tick_full(2.3)
    assert clock.short_since is None  # 0.2 s of full task in a row: over
    assert not clock.tick_short(2.4)  # a new one holds first
    instant = PartialTaskClock(after_s=0.0, task_s=0.5)
    assert instant.tick_short(1.0)
    instant.tick_full(1.1)  # one hop back is no streak, even with after_s = 0
    assert instant.short_since == 1.0
    instant.tick_full(1.2)
    assert instant.short_since is None

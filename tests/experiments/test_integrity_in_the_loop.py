"""The integrity monitor in the reverberant acoustic closed loop (RT60 300 ms, the room
scenes' identification with a lead-in gap): in this run a lost track is re-acquired ~850 us
from its source (the far end-fire); the robot holds with reason 'integrity' instead of
servoing on it, and ends nearer home than it started. The failing source's confidence is
reported 0, and the confidences reported are calibrated (``pipeline.confidence``, on the
conservative side in this room, where tracks are often young): of the tracks reported with
confidence >= 0.5, at least 95 % are within one sample of their source, and every one
reported >= 0.9 is."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from service.experiments.campaign import teach
from service.experiments.setup import (
    FIG3_HOME,
    ROOM_IDENTIFICATION_GAP_S,
    ROOM_IDENTIFICATION_S,
    Reverb,
    Setup,
)
from service.messages import Pose2D
from service.simulation.closed_loop import run_closed_loop

WRONG_S = 2 / 16000  # a track this far from its source's true tau is on another peak


@pytest.mark.timeout(240)
def test_a_wrong_track_holds_with_reason_integrity_and_the_robot_does_not_drive_away() -> None:
    setup = Setup(reverb=Reverb(rt60_s=0.3), identification_s=ROOM_IDENTIFICATION_S,
                  identification_gap_s=ROOM_IDENTIFICATION_GAP_S)
    cond = setup.condition("rt60 300", FIG3_HOME, seed=1)
    cond = replace(cond, settings=replace(cond.settings, max_time_s=12.0))
    taught = teach(cond)
    start = Pose2D(FIG3_HOME.x - 0.3, FIG3_HOME.y - 0.2, FIG3_HOME.theta - 0.1)
    room = cond.room.model_copy(update={"seed": 100})
    run = run_closed_loop(room, cond.tdoa, cond.control, taught, start, cond.settings)
    wrong = np.any(np.abs(run.taus - run.true_taus) > WRONG_S, axis=1)
    servoing = np.array([s == "servoing" for s in run.states])
    assert wrong.sum() > 50  # the wrong track is there: what the monitor must catch
    assert not np.any(wrong & servoing)  # never a command from a track on another peak
    assert "integrity" in run.reasons
    assert run.confidences is not None
    held = np.array([r == "integrity" for r in run.reasons])
    assert np.all(np.min(run.confidences[held], axis=1) == 0.0)
    likely = run.confidences >= 0.5
    right = np.abs(run.taus - run.true_taus) <= 1 / 16000
    assert likely.sum() > 50 and right[likely].mean() >= 0.95
    assert np.all(right[run.confidences >= 0.9])
    distance = np.hypot(run.poses[:, 0] - FIG3_HOME.x, run.poses[:, 1] - FIG3_HOME.y)
    start_distance = math.hypot(start.x - FIG3_HOME.x, start.y - FIG3_HOME.y)
    assert distance[-1] < start_distance and distance.max() <= start_distance + 0.01

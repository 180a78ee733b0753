"""A weak far source beside a loud near one stays tracked (the sidelobe-cleaned front-end).

At the Fig. 4 start (3.93, 2.21, 1 deg) S1 is 0.6 m from the microphones and S3 2.3 m: S3's
GCC peak is ~1/18 of S1's, below S1's sidelobes. Before the front-end removed each found
peak's lobe (CLEAN) and the tracker lowered its relative floor for cleaned peaks, S3 was
never tracked once all sources played, and the supervisor held the robot for the whole run.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.experiments.setup import Reverb, Setup
from service.geometry import MicPair, ideal_tau
from service.messages import Pose2D, TrackState
from service.sources.config import PoseConfig
from service.sources.sim_room import SimRoomSource
from service.tracking import TdoaTracker
from service.tracking.phases import IdentificationPhases

START = Pose2D(3.935, 2.207, math.radians(0.7))


@pytest.mark.timeout(60)
@pytest.mark.parametrize("clean", [True, False])
def test_weak_source_is_tracked_only_with_clean_sidelobes(clean: bool) -> None:
    setup = Setup(reverb=Reverb(gamma=1.0), sample_rate=16000)
    tdoa = setup.tdoa()
    tdoa = tdoa.model_copy(update={"gcc": tdoa.gcc.model_copy(update={"clean_sidelobes": clean})})
    room = setup.room_config(seed=0)
    pose = PoseConfig(x=START.x, y=START.y, theta_deg=math.degrees(START.theta))
    source = SimRoomSource(room.model_copy(update={"start_pose": pose, "block_size": 512}))
    tracker = TdoaTracker(tdoa, 3, room.mic_spacing, room.sample_rate)
    phases = IdentificationPhases(tracker, room.identification_s)
    last = None
    while (block := source.read()) is not None and block.start_time < 3 * 0.6 + 2.0:
        phases.advance(block)
        for tracks in tracker.push(block):
            last = tracks
    assert last is not None
    true = ideal_tau(START, np.array([s.position for s in room.sources]), MicPair(0.2))
    states = [s.state for s in last.sources]
    if not clean:  # the failure this guards against: S3 hidden under S1's sidelobes
        assert states[2] is not TrackState.TRACKING
        return
    assert states == [TrackState.TRACKING] * 3
    errors = np.abs(last.taus() - true)
    assert np.all(errors < 20e-6), errors * 1e6  # S3 carries S1's lobe tail: ~10 us

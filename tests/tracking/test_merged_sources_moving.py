"""Two sources that stay merged while the array moves (the bench's moving case): their
tracks coast through it instead of being lost and re-acquired on whatever peak is free."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.bench.tdoa_scenes import (
    TOLERANCE_S,
    Layout,
    mic_xyz,
    moving_signal,
    true_taus,
)
from service.dsp.config import GccPhatConfig
from service.messages import AudioBlock, TrackState
from service.tracking import TdoaConfig, TdoaTracker

FS = 16000
# layout 10 of `aural-servo bench tdoa`'s moving case: S1 and S2 cross slowly, within 90 us of
# each other for ~1.3 s, while the array turns at 20 deg/s and moves at 0.2 m/s (RT60 150 ms)
CROSSING = Layout(
    np.array([2.777, 1.7534, 1.2]),
    -0.405,
    np.array([[3.464, 0.6597, 1.1587], [3.7885, 2.7935, 1.4398], [3.0289, 0.7447, 1.0802]]),
)


@pytest.mark.timeout(60)
def test_tracks_of_crossing_sources_are_never_lost_and_keep_their_sources() -> None:
    rng = np.random.default_rng(0)
    x, pose = moving_signal(CROSSING, 150, 1.0, 2.0, rng, 0.2, math.radians(20), FS)

    def truth(t: float) -> np.ndarray:
        return true_taus(mic_xyz(*pose(t)), CROSSING.sources)

    tracker = TdoaTracker(TdoaConfig(gcc=GccPhatConfig.for_sample_rate(FS)), 3, 0.2, FS)
    for i in range(3):
        tracker.begin_identification(i)
        tracker.push(AudioBlock(x[i * FS : (i + 1) * FS], i * FS, FS, 0.0))
        tracker.end_identification()
    ok, states = [], []
    for end in range(3 * FS + 512, x.shape[0] + 1, 512):
        t = (end - 3 * FS) / FS
        rate = (truth(t + 1e-3) - truth(max(t - 1e-3, 0.0))) / 2e-3  # the motion, given
        out = tracker.push(AudioBlock(x[end - 512 : end], end - 512, FS, 0.0), rate)[-1]
        if end >= 3 * FS + 2 * 2048:  # past the averaging warm-up, as the bench scores
            ok.append(np.all(np.abs(out.taus() - truth(t)) <= TOLERANCE_S))
            states += [s.state for s in out.sources]
    assert abs(truth(1.0)[0] - truth(1.0)[1]) < 90e-6  # they do meet
    assert TrackState.LOST not in states
    assert np.mean(ok) > 0.95  # 0.56 when merged tracks were lost after 1 s

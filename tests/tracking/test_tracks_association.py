"""Kalman track maths and the gated global assignment with signature costs."""

import numpy as np
import pytest

from service.messages import TrackState
from service.tracking.association import assign, expected_profiles, signature_cost
from service.tracking.tracks import Track


def test_constant_rate_is_learned_and_coasting_follows_it() -> None:
    track = Track(reach=1e-3)
    track.start(0.0, 10e-6, 2e-4)
    rate, dt = 150e-6, 0.032  # [s/s], [s]
    rng = np.random.default_rng(0)
    for k in range(1, 80):
        track.predict(dt, 0.0, 3e-4, 2e-6)
        track.update(rate * k * dt + rng.normal(0, 3e-6), 0.0, 0.0, (5e-6) ** 2, 2e-3)
    assert track.rate_bias == pytest.approx(rate, abs=15e-6)
    before, std_before = track.tau, track.std
    for _ in range(10):  # no measurements: coast on the learned rate, variance grows
        track.predict(dt, 0.0, 3e-4, 2e-6)
    assert track.tau == pytest.approx(before + 10 * dt * rate, abs=8e-6)
    assert track.std > 2 * std_before


def test_given_motion_rate_and_lag_are_compensated() -> None:
    track = Track(reach=1e-3)
    track.start(0.0, 5e-6, 1e-5)
    u, dt, lag = -200e-6, 0.032, 0.1  # commanded tau rate [s/s]; the estimate is 0.1 s old
    for k in range(1, 40):
        track.predict(dt, u, 3e-5, 2e-6)
        seen = u * (k * dt - lag)  # tau as it was lag seconds ago
        track.update(seen, lag, u, (5e-6) ** 2, 2e-3)
    assert track.tau == pytest.approx(u * 39 * dt, abs=2e-6)
    assert abs(track.rate_bias) < 10e-6


def test_tau_is_clipped_to_the_physical_range() -> None:
    track = Track(reach=6e-4)
    track.start(5.9e-4, 5e-6, 1e-4)
    for _ in range(30):
        track.predict(0.032, 1e-3, 3e-5, 2e-6)
    assert track.tau <= 6e-4


def test_lost_message_has_zero_confidence_and_no_nan() -> None:
    track = Track(reach=6e-4)
    track.state = TrackState.LOST
    msg = track.message(0.7)
    assert msg.confidence == 0.0 and np.isfinite(msg.tau_s) and np.isfinite(msg.std_s)


def test_assignment_takes_the_globally_cheapest_pairs() -> None:
    # two tracks both nearest to peak 0; globally, track 1 must take peak 1
    y = np.array([[1e-6, 30e-6], [8e-6, 12e-6]])
    s = np.full_like(y, (10e-6) ** 2)
    got = assign(y, s, np.ones_like(y, dtype=bool), np.full(2, 60e-6), 16.0)
    assert got.tolist() == [0, 1]


def test_outside_the_gate_is_a_miss() -> None:
    y = np.array([[70e-6, -90e-6]])
    s = np.full_like(y, (10e-6) ** 2)
    assert assign(y, s, np.ones_like(y, dtype=bool), np.array([62.5e-6]), 16.0).tolist() == [-1]


def test_signature_breaks_a_tie_in_tau() -> None:
    power = np.array([[9.0, 9.0, 1.0, 1.0], [1.0, 1.0, 9.0, 9.0]])  # low- and high-band source
    profiles = expected_profiles(power)
    coherence = np.array([[0.05, 0.05, 0.4, 0.4], [0.4, 0.4, 0.05, 0.05]])  # high, low peak
    sig = signature_cost(coherence, profiles)
    assert sig[0, 1] < sig[0, 0] and sig[1, 0] < sig[1, 1]
    y = np.full((2, 2), 5e-6)  # both peaks equally near both tracks
    s = np.full_like(y, (10e-6) ** 2)
    got = assign(y, s, np.ones_like(y, dtype=bool), np.full(2, 60e-6), 16.0, 4.0 * sig)
    assert got.tolist() == [1, 0]


def test_at_equal_distance_the_stronger_peak_wins_with_the_likelihood_cost() -> None:
    # one track, a weak peak 10 us below and a strong one 11 us above its prediction (a
    # reverberant room at gamma 0.7: the direct path and an early reflection)
    y = np.array([[-10e-6, 11e-6]])
    best = np.array([(8e-6) ** 2 + (4e-6) ** 2])  # full-confidence peak + the track's p00
    s = np.array([[(32e-6) ** 2, (9e-6) ** 2]]) + (4e-6) ** 2  # weak: 4x the std
    gate = np.array([60e-6])
    assert assign(y, s, np.ones_like(y, dtype=bool), gate, 16.0).tolist() == [0]  # y^2/S alone
    assert assign(y, s, np.ones_like(y, dtype=bool), gate, 16.0, None, best).tolist() == [1]
    # the log term never makes a lone peak inside the gate worse than a miss at 4 sigmas
    lone = assign(y[:, :1], s[:, :1], np.ones((1, 1), dtype=bool), gate, 16.0, None, best)
    assert lone.tolist() == [0]


def _live(tau: float) -> Track:
    track = Track(reach=1e-3)
    track.start(tau, 5e-6, 1e-5)
    track.state = TrackState.COASTING
    return track


def test_merged_tracks_are_kept_only_while_a_peak_is_heard_near_them() -> None:
    from service.dsp.gcc_phat import FrameCheck, GccResult
    from service.tracking.config import TrackerConfig
    from service.tracking.tracks import merged_and_heard

    def result(taus, heights) -> GccResult:
        return GccResult(np.array(taus), np.array(heights), np.zeros((len(taus), 1)),
                         np.zeros(1), 0.07, FrameCheck.OK)

    cfg = TrackerConfig()
    moving = [True] * 3
    tracks = [_live(100e-6), _live(140e-6), _live(-300e-6)]
    picks = [None, None, (-300e-6, 0.3, 0.07)]
    heard = result([120e-6, -300e-6], [0.4, 0.3])
    assert merged_and_heard(tracks, picks, heard, cfg, moving) == [True, True, False]
    still = [False] * 3  # held still they would stay merged: the lost rule stands
    assert merged_and_heard(tracks, picks, heard, cfg, still) == [False, False, False]
    silent = result([-300e-6], [0.3])  # the pair's sources stopped: they may become lost
    assert merged_and_heard(tracks, picks, silent, cfg, moving) == [False, False, False]
    weak = result([120e-6, -300e-6], [cfg.min_height / 2, 0.3])
    assert merged_and_heard(tracks, picks, weak, cfg, moving) == [False, False, False]
    apart = [_live(100e-6), _live(300e-6), _live(-300e-6)]  # no other track that near
    assert merged_and_heard(apart, picks, heard, cfg, moving) == [False, False, False]
    assert merged_and_heard(tracks, [(0.0, 0.3, 0.07)] * 3, heard, cfg, moving) is None

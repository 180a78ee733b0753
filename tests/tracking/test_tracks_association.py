"""Kalman track maths and the gated global assignment with signature costs (the compiled
functions of ``tracks`` and ``association``, on track rows and the parameter vector)."""

import numpy as np
import pytest

from service.tracking.association import (
    expected_profiles,
    gated_assignment,
    merged_and_heard,
    signature_mismatch,
)
from service.tracking.config import TrackerConfig
from service.tracking.tracks import (
    BIAS,
    COASTING,
    LOST,
    N_COLUMNS,
    STATE,
    TAU,
    message,
    parameters,
    predict,
    start,
    update,
)

MIN_SEPARATION_S = 2.0 / 16000


def _par(reach: float = 1e-3, **fields: float) -> np.ndarray:
    return parameters(TrackerConfig(**fields), reach, MIN_SEPARATION_S)


def _row(tau: float, tau_std: float, par: np.ndarray) -> np.ndarray:
    row = np.zeros(N_COLUMNS)
    start(row, tau, tau_std, par)
    return row


def test_constant_rate_is_learned_and_coasting_follows_it() -> None:
    par = _par(rate_noise_free=3e-4, tau_noise=2e-6, init_rate_std=2e-4, measurement_std_s=5e-6,
               full_confidence_height=0.3, max_rate=2e-3)
    row = _row(0.0, 10e-6, par)
    rate, dt = 150e-6, 0.032  # [s/s], [s]
    rng = np.random.default_rng(0)
    for k in range(1, 80):
        predict(row, dt, 0.0, False, par)
        update(row, rate * k * dt + rng.normal(0, 3e-6), 0.3, 0.0, 0.0, 1.0, 10e-6, par)
    assert row[BIAS] == pytest.approx(rate, abs=15e-6)
    out_before, out_after = np.zeros(4), np.zeros(4)
    message(row, 1.0, par, out_before)
    for _ in range(10):  # no measurements: coast on the learned rate, variance grows
        predict(row, dt, 0.0, False, par)
    message(row, 1.0, par, out_after)
    assert out_after[0] == pytest.approx(out_before[0] + 10 * dt * rate, abs=8e-6)
    assert out_after[1] > 2 * out_before[1]


def test_given_motion_rate_and_lag_are_compensated() -> None:
    par = _par(rate_noise_aided=3e-5, tau_noise=2e-6, init_rate_std=1e-5, measurement_std_s=5e-6,
               full_confidence_height=0.3)
    row = _row(0.0, 5e-6, par)
    u, dt, lag = -200e-6, 0.032, 0.1  # commanded tau rate [s/s]; the estimate is 0.1 s old
    for k in range(1, 40):
        predict(row, dt, u, True, par)
        seen = u * (k * dt - lag)  # tau as it was lag seconds ago
        update(row, seen, 0.3, lag, u, 1.0, 5e-6, par)
    assert row[TAU] == pytest.approx(u * 39 * dt, abs=2e-6)
    assert abs(row[BIAS]) < 10e-6


def test_tau_is_clipped_to_the_physical_range() -> None:
    par = _par(reach=6e-4)
    row = _row(5.9e-4, 5e-6, par)
    for _ in range(30):
        predict(row, 0.032, 1e-3, True, par)
    assert row[TAU] <= 6e-4


def test_commanded_still_a_coasting_track_forgets_its_rate() -> None:
    par = _par()
    row = _row(1e-4, 5e-6, par)
    row[BIAS] = 3e-4
    predict(row, 0.032, 0.0, True, par)  # COASTING, the array commanded still
    assert row[BIAS] == 0.0 and row[TAU] == 1e-4


def test_lost_message_has_zero_confidence_and_no_nan() -> None:
    par = _par(reach=6e-4)
    row = np.full(N_COLUMNS, np.nan)
    row[STATE] = LOST
    out = np.zeros(4)
    message(row, 0.7, par, out)
    assert out[2] == 0.0 and np.isfinite(out[0]) and np.isfinite(out[1])


def _assign(y: np.ndarray, s: np.ndarray, gate: np.ndarray, extra: np.ndarray | None = None,
            best: np.ndarray | None = None) -> list[int]:
    n, k = y.shape
    return gated_assignment(y, s, np.ones((n, k), dtype=np.bool_), gate, 16.0,
                            np.zeros((n, k)) if extra is None else extra,
                            np.ones(n) if best is None else best, best is not None).tolist()


def test_assignment_takes_the_globally_cheapest_pairs() -> None:
    # two tracks both nearest to peak 0; globally, track 1 must take peak 1
    y = np.array([[1e-6, 30e-6], [8e-6, 12e-6]])
    s = np.full_like(y, (10e-6) ** 2)
    assert _assign(y, s, np.full(2, 60e-6)) == [0, 1]


def test_outside_the_gate_is_a_miss() -> None:
    y = np.array([[70e-6, -90e-6]])
    s = np.full_like(y, (10e-6) ** 2)
    assert _assign(y, s, np.array([62.5e-6])) == [-1]


def test_signature_breaks_a_tie_in_tau() -> None:
    power = np.array([[9.0, 9.0, 1.0, 1.0], [1.0, 1.0, 9.0, 9.0]])  # low- and high-band source
    profiles = expected_profiles(power)
    coherence = np.array([[0.05, 0.05, 0.4, 0.4], [0.4, 0.4, 0.05, 0.05]])  # high, low peak
    sig = signature_mismatch(coherence, profiles)
    assert sig[0, 1] < sig[0, 0] and sig[1, 0] < sig[1, 1]
    y = np.full((2, 2), 5e-6)  # both peaks equally near both tracks
    s = np.full_like(y, (10e-6) ** 2)
    assert _assign(y, s, np.full(2, 60e-6), 4.0 * sig) == [1, 0]


def test_at_equal_distance_the_stronger_peak_wins_with_the_likelihood_cost() -> None:
    # one track, a weak peak 10 us below and a strong one 11 us above its prediction (a
    # reverberant room at gamma 0.7: the direct path and an early reflection)
    y = np.array([[-10e-6, 11e-6]])
    best = np.array([(8e-6) ** 2 + (4e-6) ** 2])  # full-confidence peak + the track's p00
    s = np.array([[(32e-6) ** 2, (9e-6) ** 2]]) + (4e-6) ** 2  # weak: 4x the std
    gate = np.array([60e-6])
    assert _assign(y, s, gate) == [0]  # y^2/S alone
    assert _assign(y, s, gate, best=best) == [1]
    # the log term never makes a lone peak inside the gate worse than a miss at 4 sigmas
    assert _assign(y[:, :1], s[:, :1], gate, best=best) == [0]


def test_merged_tracks_are_kept_only_while_a_peak_is_heard_near_them() -> None:
    par = _par()
    cfg = TrackerConfig()

    def live(*taus: float) -> np.ndarray:
        rows = np.array([_row(t, 5e-6, par) for t in taus])
        rows[:, STATE] = COASTING
        return rows

    def merged(tracks: np.ndarray, picks: list[int], taus: list[float], heights: list[float],
               rate: float) -> list[bool]:
        return merged_and_heard(tracks, np.array(picks), np.array(taus), np.array(heights),
                                np.full(tracks.shape[0], rate), par).tolist()

    tracks, picks = live(100e-6, 140e-6, -300e-6), [-1, -1, 1]
    heard = ([120e-6, -300e-6], [0.4, 0.3])
    assert merged(tracks, picks, *heard, 1e-4) == [True, True, False]
    # held still they would stay merged: the lost rule stands; unknown motion likewise
    assert merged(tracks, picks, *heard, 0.0) == [False, False, False]
    assert merged(tracks, picks, *heard, np.nan) == [False, False, False]
    # the pair's sources stopped: they may become lost
    assert merged(tracks, picks, [-300e-6], [0.3], 1e-4) == [False, False, False]
    weak = ([120e-6, -300e-6], [cfg.min_height / 2, 0.3])
    assert merged(tracks, picks, *weak, 1e-4) == [False, False, False]
    apart = live(100e-6, 300e-6, -300e-6)  # no other track that near
    assert merged(apart, picks, *heard, 1e-4) == [False, False, False]

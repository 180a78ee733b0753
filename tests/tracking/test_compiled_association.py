"""The compiled association agrees with scipy's assignment and keeps the association rules."""

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from service.tracking.association import (
    FORBIDDEN,
    associate_shared,
    gated_assignment,
    min_cost_assignment,
)
from service.tracking.config import TrackerConfig
from service.tracking.tracks import COASTING, LOST, N_COLUMNS, P00, STARTED, STATE, TAU, parameters

CONFIG = TrackerConfig(
    min_height=0.02, min_relative_height=0.1, min_relative_height_cleaned=0.1,
    measurement_std_s=5e-6, full_confidence_height=0.3, gate_sigmas=4.0, gate_min_s=20e-6,
    gate_max_s=60e-6, signature_weight=0.0, merge_separation_s=10e-6, reacquire_height=0.08,
    reacquire_relative=0.5, likelihood_cost=True,
)
PAR = parameters(CONFIG, 1e-3, 60e-6)  # reach [s], the minimum peak separation [s]
NO_PROFILES = np.zeros((0, 4))


@pytest.mark.parametrize("shape", [(1, 1), (2, 5), (3, 3), (4, 9), (5, 2), (6, 4)])
def test_min_cost_assignment_reaches_scipys_optimum(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(shape[0] * 10 + shape[1])
    for _ in range(50):
        cost = rng.exponential(1.0, shape)
        cost[rng.random(shape) < 0.3] = FORBIDDEN
        got = min_cost_assignment(cost)
        rows, cols = linear_sum_assignment(cost)
        taken = got[got >= 0]
        assert taken.size == min(shape) and np.unique(taken).size == taken.size
        ours = cost[np.nonzero(got >= 0)[0], taken].sum()
        assert ours == pytest.approx(cost[rows, cols].sum(), rel=1e-12)


def test_contended_peaks_follow_the_augmented_problem() -> None:
    rng = np.random.default_rng(7)
    for _ in range(100):
        n, k = rng.integers(1, 5), rng.integers(1, 7)
        y = rng.normal(0.0, 30e-6, (n, k))
        s = rng.uniform(1.0, 4.0, (n, k)) * (8e-6) ** 2
        gate = np.full(n, 50e-6)
        got = gated_assignment(y, s, np.ones((n, k), dtype=bool), gate, 16.0,
                               np.zeros((n, k)), np.ones(n), False)
        ok = np.abs(y) <= gate[:, None]
        full = np.full((n, k + n), FORBIDDEN)
        full[:, :k] = np.where(ok, y * y / s, FORBIDDEN)
        full[np.arange(n), k + np.arange(n)] = 16.0
        rows, cols = linear_sum_assignment(full)
        want = [int(c) if c < k and ok[r, c] else -1 for r, c in zip(rows, cols, strict=True)]
        assert got.tolist() == want


def _associate(taus, heights, tau, started, live, u=None):
    n = len(tau)
    tracks = np.zeros((n, N_COLUMNS))
    tracks[:, TAU], tracks[:, P00] = tau, (4e-6) ** 2
    tracks[:, STARTED] = started
    tracks[:, STATE] = np.where(live, COASTING, LOST)
    return associate_shared(
        tracks, np.zeros(n) if u is None else np.array(u), np.array(taus), np.array(heights),
        np.zeros((len(taus), 4)), 0.05, True, NO_PROFILES, PAR,
    ).tolist()


def test_live_tracks_take_their_gated_peaks_and_new_tracks_the_highest_free_one() -> None:
    # peaks highest first; track 0 live near -200 us, track 1 never started
    got = _associate([300e-6, -195e-6, 100e-6], [0.6, 0.4, 0.3], [-200e-6, 0.0],
                     [True, False], [True, False])
    assert got == [1, 0]


def test_a_lost_track_takes_the_free_peak_nearest_its_last_tau_not_the_highest() -> None:
    got = _associate([300e-6, -150e-6], [0.6, 0.4], [-180e-6], [True], [False])
    assert got == [1]


def test_peaks_below_the_floors_are_never_taken() -> None:
    # 0.05 is strong enough to track (>= 0.1 x 0.45) but below the re-acquisition height
    assert _associate([300e-6, -150e-6], [0.45, 0.05], [-180e-6], [True], [False]) == [0]
    assert _associate([300e-6, -150e-6], [0.45, 0.05], [-150e-6], [True], [True]) == [1]


def test_merged_tracks_take_nothing_and_the_motion_shifts_the_innovation() -> None:
    assert _associate([100e-6], [0.5], [100e-6, 104e-6], [True, True], [True, True]) == [-1, -1]
    # the peak is 0.05 s old: with tau_dot = 2 ms/s it is seen 100 us before the track's tau
    assert _associate([0.0], [0.5], [100e-6], [True], [True], [2e-3]) == [0]
    assert _associate([0.0], [0.5], [100e-6], [True], [True]) == [-1]

"""First arrivals with a track's gate (``arrivals.pair_arrivals``), on synthetic impulse
responses: a unit-power complex noise floor, a weak direct path and a strong later reflection
at known lags, the TDOA's fraction of a sample in the carrier phases."""

from __future__ import annotations

import math

import numpy as np

from service.beacons.arrivals import HEARD, NOT_HEARD, pair_arrivals

P = 2048
SEARCH_BACK, NOISE_LEN, MAX_LAG = 192, 256, 10
FIRST, RELATIVE, DETECT = 10 ** 0.9, 10 ** -1.5, 10.0  # 9 dB, -15 dB, 10 dB
GATE, GATE_SNR, BALANCE = 2, 10 ** 0.4, 10 ** 0.6  # samples, 4 dB, 6 dB
F_C = 0.25  # carrier [cycles per sample]
DIRECT, REFLECTION, TDOA = 700, 760, 3.3  # [samples] mic 1's lags, t2 - t1


def responses(direct_db: float, reflection_db: float = 20.0, seed: int = 0) -> np.ndarray:
    """(2, 1, P) complex64: the floor, the direct path at DIRECT (mic 1) and DIRECT + 3 (mic
    2) ``direct_db`` over it, the reflection ``reflection_db`` over it 60 samples later, mic
    2's phases late by TDOA - 3 samples of carrier."""
    rng = np.random.default_rng(seed)
    h = (rng.standard_normal((2, 1, P)) + 1j * rng.standard_normal((2, 1, P))) / math.sqrt(2)
    late = np.exp(-2j * math.pi * F_C * (TDOA - 3))
    for lag, db in ((DIRECT, direct_db), (REFLECTION, reflection_db)):
        amplitude = 10 ** (db / 20)
        h[0, 0, lag - 1: lag + 2] = amplitude * np.array([0.6, 1.0, 0.6])
        h[1, 0, lag + 2: lag + 5] = amplitude * np.array([0.6, 1.0, 0.6]) * late
    return h.astype(np.complex64)


def arrivals(h: np.ndarray, predicted: tuple[float, float] | None,
             balance: float = BALANCE) -> tuple[float, int, np.ndarray]:
    """(tau [samples], status, lags (2, 1) out) of ``pair_arrivals`` on this hop's power."""
    power = (np.abs(h) ** 2).astype(np.float64)
    gate = np.full((2, 1), np.nan)
    if predicted is not None:
        gate[:, 0] = predicted
    lags, tau, snr = np.zeros((2, 1)), np.zeros(1), np.zeros(1)
    status = np.zeros(1, dtype=np.int64)
    pair_arrivals(h, SEARCH_BACK, NOISE_LEN, FIRST, RELATIVE, DETECT, MAX_LAG, balance, F_C,
                  power, gate, GATE, GATE_SNR, lags, tau, snr, status)
    return float(tau[0]), int(status[0]), lags


def test_without_a_track_a_direct_path_under_the_threshold_leaves_the_reflection() -> None:
    _, status, lags = arrivals(responses(direct_db=7.0), None)
    assert status == HEARD and abs(lags[0, 0] - REFLECTION) <= 0.5


def test_a_track_keeps_the_faded_direct_path_over_a_later_reflection() -> None:
    tau, status, lags = arrivals(responses(direct_db=7.0), (DIRECT + 1.5, DIRECT + 4.5))
    assert status == HEARD
    assert abs(lags[0, 0] - DIRECT) <= 0.5 and abs(lags[1, 0] - DIRECT - 3) <= 0.5
    assert abs(tau - TDOA) < 1e-3  # the carrier phases' fraction of a sample


def test_an_earlier_direct_path_found_wins_over_a_track_on_a_reflection() -> None:
    _, status, lags = arrivals(responses(direct_db=14.0), (REFLECTION, REFLECTION + 3))
    assert status == HEARD and abs(lags[0, 0] - DIRECT) <= 0.5


def test_a_weak_peak_on_one_microphone_is_not_the_partner_of_a_strong_direct_path() -> None:
    """A 12 dB floor peak on microphone 2 two samples before microphone 1's 22 dB direct path:
    within the pair's delay, but 10 dB weaker than its partner."""
    h = responses(direct_db=22.0, reflection_db=25.0)
    h[1, 0, DIRECT - 3: DIRECT] = 10 ** (12 / 20) * np.array([0.6, 1.0, 0.6])
    tau, status, lags = arrivals(h, None)
    assert status == HEARD and abs(lags[1, 0] - DIRECT - 3) <= 0.5
    assert abs(tau - TDOA) < 1e-3
    _, _, unbalanced = arrivals(h, None, balance=1e3)
    assert abs(unbalanced[1, 0] - (DIRECT - 2)) <= 0.5


def test_a_gate_on_the_floor_alone_is_rarely_taken() -> None:
    """A gate's false alarms on a floor alone: both microphones' highest of its 5 taps over 4 dB,
    at most (1 - (1 - e^-2.51)^5)^2 = 12 % (fewer here: the silenced arrivals' taps)."""
    taken = 0
    for seed in range(300):
        _, status, lags = arrivals(responses(-30.0, -30.0, seed), (DIRECT, DIRECT + 3))
        assert (status == HEARD) == np.isfinite(lags[0, 0])
        taken += status != NOT_HEARD
    assert 0.03 < taken / 300 < 0.2

"""tau* from teaching: the together-phase median, unless a track jumped to a reflection."""

import numpy as np

from service.tracking.identification import taught_tau_star


def test_median_kept_when_close_to_identified() -> None:
    rng = np.random.default_rng(0)
    taus = np.array([400e-6, 130e-6, -144e-6]) + 2e-6 * rng.standard_normal((60, 3))
    alone = np.array([405e-6, 131e-6, -140e-6])  # a few us of mixture bias: kept
    tau_star, spread, jumped = taught_tau_star(taus, alone, 15e-6)
    np.testing.assert_allclose(tau_star, np.median(taus, axis=0))
    assert not jumped.any()
    assert (spread < 5e-6).all()


def test_jumped_track_takes_identified_tau() -> None:
    # RT60 150 ms at 48 kHz: S3 identified alone at -143.8 us, its track took the floor/ceiling
    # image pair (-95 us) once all sources played
    taus = np.tile([410e-6, 130.7e-6, -95e-6], (60, 1))
    taus[:5, 2] = -143e-6
    alone = np.array([410e-6, 130.7e-6, -143.8e-6])
    tau_star, spread, jumped = taught_tau_star(taus, alone, 15e-6)
    assert jumped.tolist() == [False, False, True]
    np.testing.assert_allclose(tau_star, alone)
    assert spread[2] > 15e-6  # the spread shows the disagreement


def test_zero_threshold_is_the_plain_median() -> None:
    taus = np.tile([410e-6, -95e-6], (10, 1))
    tau_star, _, jumped = taught_tau_star(taus, [300e-6, -143e-6], 0.0)
    np.testing.assert_allclose(tau_star, [410e-6, -95e-6])
    assert not jumped.any()

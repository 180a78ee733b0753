"""The calibrated confidence (``service.pipeline.confidence``): it never exceeds the tracker's
own, it falls with the evidence against a track, and its fit recovers a logistic model."""

from __future__ import annotations

import numpy as np
import pytest

from service.messages import SourceTdoa, TdoaTracks, TrackState
from service.pipeline.confidence import (
    FEATURES,
    ConfidenceCalibrator,
    ConfidenceConfig,
    fit_weights,
)

TRACKING, LOST = TrackState.TRACKING, TrackState.LOST


def tracks(k: int, taus, confidence=(1.0, 1.0, 1.0), states=(TRACKING,) * 3,
           mismatch=(0.1, 0.1, 0.1), nis=(0.5, 0.5, 0.5)) -> TdoaTracks:
    sources = tuple(SourceTdoa(t, 3e-6, c, s, v, m) for t, c, s, m, v in
                    zip(taus, confidence, states, mismatch, nis, strict=True))
    return TdoaTracks(512 * k, 0.032 * k, sources)


def final(calibrator: ConfidenceCalibrator, hops) -> np.ndarray:
    out = None
    for h in hops:
        out = calibrator.calibrate(h, True)
    assert out is not None
    return out.confidences()


def test_the_calibrated_confidence_never_exceeds_the_tracker_s() -> None:
    rng = np.random.default_rng(3)
    calibrator = ConfidenceCalibrator(ConfidenceConfig(), 3)
    for k in range(300):
        raw = tracks(k, rng.uniform(-5e-4, 5e-4, 3), rng.uniform(0, 1, 3),
                     tuple(rng.choice([TRACKING, LOST], 3)), rng.uniform(-1, 1, 3),
                     rng.uniform(-1, 20, 3))
        calibrated = calibrator.calibrate(raw, bool(k % 2)).confidences()
        assert np.all(calibrated <= raw.confidences()) and np.all(calibrated >= 0)


def test_evidence_against_a_track_lowers_its_confidence() -> None:
    taus = (-3e-4, 1e-4, 4e-4)
    settled = final(ConfidenceCalibrator(ConfidenceConfig(), 3),
                    [tracks(k, taus) for k in range(120)])
    assert np.all(settled > 0.9)  # old tracks, apart, sounding like their sources
    on_one_peak = final(ConfidenceCalibrator(ConfidenceConfig(), 3),
                        [tracks(k, (-3e-4, 3.9e-4, 4e-4)) for k in range(120)])
    assert on_one_peak[1] < settled[1] and on_one_peak[0] == pytest.approx(settled[0])
    back = [tracks(k, taus) for k in range(110)] + [tracks(110, taus, states=(
        TRACKING, TRACKING, LOST))] + [tracks(111 + k, taus) for k in range(9)]
    reacquired = final(ConfidenceCalibrator(ConfidenceConfig(), 3), back)
    assert reacquired[2] < settled[2]
    unlike = final(ConfidenceCalibrator(ConfidenceConfig(), 3),
                   [tracks(k, taus, mismatch=(0.1, 0.1, 0.7)) for k in range(120)])
    assert unlike[2] < 0.9 * settled[2]


def test_the_fit_recovers_a_logistic_model() -> None:
    rng = np.random.default_rng(5)
    x = np.column_stack([np.ones(20000), rng.normal(size=(20000, 2))])
    w = np.array([0.5, 2.0, -1.0])
    right = rng.uniform(size=20000) < 1.0 / (1.0 + np.exp(-(x @ w)))
    np.testing.assert_allclose(fit_weights(x, right), w, atol=0.1)


def test_the_weights_name_every_feature() -> None:
    assert len(ConfidenceConfig().weights) == len(FEATURES)
    with pytest.raises(ValueError):
        ConfidenceConfig(weights=(1.0,))

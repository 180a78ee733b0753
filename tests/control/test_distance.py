"""The online distance estimate (eq. 10): known geometry, known motion -> known distances."""

from __future__ import annotations

import math

import numpy as np

from service.control.distance import DistanceEstimator, DistanceEstimatorConfig
from service.control.features import TdoaFeatures
from service.geometry import MicPair, directions_and_distances, ideal_tau
from service.messages import Pose2D
from service.scene import DEFAULT_SCENE

MICS = MicPair(0.2)
SOURCES = DEFAULT_SCENE.source_array()
DT = 0.032  # one hop [s]


def drive(u: np.ndarray, seconds: float, trusted=None) -> tuple[DistanceEstimator, np.ndarray]:
    """Move the mic frame with the constant mic-frame velocity u (3,) from the scene's start,
    feeding exact far-field features; returns the estimator and the true distances (3,) [m]
    averaged over the estimate's memory (forgetting 0.98: the last ~50 hops, 1.6 s)."""
    estimator = DistanceEstimator(3, DistanceEstimatorConfig(prior_m=1.5))
    pose = DEFAULT_SCENE.start.to_pose()
    recent: list[np.ndarray] = []
    for _ in range(round(seconds / DT)):
        recent = [*recent[-49:], directions_and_distances(pose, SOURCES)[1]]
        features = TdoaFeatures.measured(ideal_tau(pose, SOURCES, MICS), MICS.max_tau)
        estimator.update(features, u, DT, trusted)
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        pose = Pose2D(pose.x + (c * u[0] - s * u[1]) * DT, pose.y + (s * u[0] + c * u[1]) * DT,
                      pose.theta + u[2] * DT)
    return estimator, np.mean(recent, axis=0)


def test_translating_reveals_every_distance() -> None:
    estimator, truth = drive(np.array([0.15, 0.1, 0.05]), 4.0)
    np.testing.assert_allclose(estimator.distances, truth, rtol=0.05)


def test_rotating_in_place_teaches_nothing() -> None:
    estimator, _ = drive(np.array([0.0, 0.0, 0.3]), 4.0)
    np.testing.assert_allclose(estimator.distances, 1.5, rtol=1e-9)


def test_an_untrusted_source_keeps_its_estimate() -> None:
    """A coasting track's tau is the motion prior the estimate itself made: no learning."""
    estimator, truth = drive(np.array([0.15, 0.1, 0.05]), 4.0, trusted=[True, False, True])
    np.testing.assert_allclose(estimator.distances[[0, 2]], truth[[0, 2]], rtol=0.05)
    assert estimator.distances[1] == 1.5

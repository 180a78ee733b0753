"""Interaction matrices against finite differences of the geometry; tau <-> alpha guards."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.control.features import TdoaFeatures, alpha_to_tau, clamp_tau, jacobian_alpha
from service.errors import AuralServoError, GeometryError
from service.geometry import FieldModel, MicPair, directions_and_distances, ideal_tau
from service.kinematics import integrate_body_twist
from service.messages import Pose2D

MICS = MicPair(0.2)
A = MICS.max_tau


def jacobian_tau(tau, ell, max_tau: float) -> np.ndarray:
    """J_tau (n, 3) of features measured at tau (n,) [s] for distances ell [m]."""
    return TdoaFeatures.measured(tau, max_tau, 0.0).interaction(ell)


def random_layout(rng: np.random.Generator, n: int) -> tuple[Pose2D, np.ndarray]:
    """A random mic pose and n sources in its front half plane (alpha in (5, 175) deg)."""
    pose = Pose2D(rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-math.pi, math.pi))
    alpha = rng.uniform(math.radians(5), math.radians(175), n)
    ell = rng.uniform(0.5, 4.0, n)
    local = np.column_stack((ell * np.cos(alpha), ell * np.sin(alpha)))
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    world = local @ np.array([[c, s], [-s, c]]) + np.array([pose.x, pose.y])
    return pose, world


def finite_difference(pose: Pose2D, feature, h: float = 1e-6) -> np.ndarray:
    """Central differences of feature(pose) along each body velocity axis (vx, vy, wz)."""
    columns = []
    for axis in range(3):
        u = np.zeros(3)
        u[axis] = 1.0
        plus = feature(integrate_body_twist(pose, *u, dt=h))
        minus = feature(integrate_body_twist(pose, *(-u), dt=h))
        columns.append((plus - minus) / (2 * h))
    return np.column_stack(columns)


def test_jacobians_equal_central_finite_differences_at_200_layouts() -> None:
    rng = np.random.default_rng(7)
    worst_alpha = worst_tau = 0.0
    for _ in range(200):
        pose, sources = random_layout(rng, int(rng.integers(1, 5)))
        alpha, ell = directions_and_distances(pose, sources)
        tau = ideal_tau(pose, sources, MICS, FieldModel.FAR)

        j_alpha = jacobian_alpha(alpha, ell)
        fd_alpha = finite_difference(pose, lambda p, s=sources: directions_and_distances(p, s)[0])
        worst_alpha = max(worst_alpha, np.linalg.norm(fd_alpha - j_alpha) / np.linalg.norm(j_alpha))

        j_tau = jacobian_tau(tau, ell, A)
        fd_tau = finite_difference(pose, lambda p, s=sources: ideal_tau(p, s, MICS, FieldModel.FAR))
        worst_tau = max(worst_tau, np.linalg.norm(fd_tau - j_tau) / np.linalg.norm(j_tau))
    assert worst_alpha <= 1e-6
    assert worst_tau <= 1e-6


def test_jacobian_tau_is_minus_a_sin_alpha_times_jacobian_alpha() -> None:
    alpha = np.radians([31.0, 85.0, 118.0])
    ell = np.array([1.5, 1.5, 2.0])
    expected = -A * np.sin(alpha)[:, None] * jacobian_alpha(alpha, ell)  # eq. 15
    np.testing.assert_allclose(jacobian_tau(alpha_to_tau(alpha, A), ell, A), expected, rtol=1e-12)


def test_sign_convention_source_nearer_mic_one_gives_positive_tau() -> None:
    pose = Pose2D(0.0, 0.0, 0.0)  # mic 1 at (+0.1, 0)
    tau_far = ideal_tau(pose, [[2.0, 0.5]], MICS, FieldModel.FAR)[0]
    tau_near = ideal_tau(pose, [[2.0, 0.5]], MICS, FieldModel.NEAR)[0]
    assert tau_far > 0 and tau_near > 0
    assert tau_near == pytest.approx(tau_far, rel=0.01)  # 2 m away: far field is good to 1 %


def test_tau_alpha_round_trip_and_end_fire_guard() -> None:
    alpha = np.radians([0.0, 30.0, 90.0, 150.0, 180.0])
    np.testing.assert_allclose(TdoaFeatures.measured(alpha_to_tau(alpha, A), A).alpha, alpha,
                               atol=1e-7)
    clamped, degenerate = clamp_tau([1.02 * A, -A, 0.5 * A], A, tolerance=0.05)
    np.testing.assert_array_equal(clamped, [A, -A, 0.5 * A])
    np.testing.assert_array_equal(degenerate, [True, True, False])
    features = TdoaFeatures.measured([1.03 * A], A)
    assert features.degenerate[0]
    np.testing.assert_array_equal(features.interaction(1.0), np.zeros((1, 3)))
    assert np.all(np.isfinite(features.alpha))


@pytest.mark.parametrize(
    "tau",
    [[math.nan], [math.inf], [-math.inf], [1.2 * A], [], [[1e-4, 2e-4]]],
    ids=["nan", "inf", "-inf", "beyond-A", "empty", "2-D"],
)
def test_bad_tau_raises_project_error(tau: list) -> None:
    with pytest.raises(GeometryError):
        TdoaFeatures.measured(tau, A)


@pytest.mark.parametrize("spacing", [-0.2, 0.0, math.nan, math.inf])
def test_bad_spacing_raises_project_error(spacing: float) -> None:
    with pytest.raises(AuralServoError):
        MicPair(spacing)


def test_one_distance_stands_for_all_and_a_bad_one_is_refused() -> None:
    features = TdoaFeatures.measured([-2e-4, 1e-4, 5e-4], A)
    np.testing.assert_array_equal(features.interaction(4.0), features.interaction([4.0] * 3))
    with pytest.raises(GeometryError):
        features.interaction([1.0, -2.0, 3.0])


def test_bad_distances_raise() -> None:
    with pytest.raises(GeometryError):
        jacobian_tau([1e-4, 2e-4], [1.0, 2.0, 3.0], A)
    with pytest.raises(GeometryError):
        jacobian_alpha([0.5], [-1.0])
    with pytest.raises(GeometryError):
        jacobian_alpha([0.5], [math.nan])

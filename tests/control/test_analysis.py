"""Pose analysis (Section III): kernels, virtual-link class, determinant, singular circle."""

from __future__ import annotations

import math

import numpy as np

from service.control.analysis import (
    analyze_pose,
    circumscribed_circle,
    determinant_three,
    kernel_one_source,
    kernel_two_sources,
    singular_circle_distance,
)
from service.control.features import jacobian_alpha
from service.geometry import directions_and_distances
from service.messages import Pose2D
from service.scene import DEFAULT_SCENE

SOURCES = DEFAULT_SCENE.source_array()


def test_kernel_of_one_source_annihilates_j_alpha() -> None:
    for alpha, ell in [(0.3, 1.0), (1.2, 2.5), (2.9, 0.7)]:
        kernel = kernel_one_source(alpha, ell)
        assert np.linalg.matrix_rank(kernel) == 2
        np.testing.assert_allclose(jacobian_alpha([alpha], [ell]) @ kernel, 0.0, atol=1e-12)


def test_kernel_of_two_sources_annihilates_j_alpha() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        alpha = rng.uniform(0.1, math.pi - 0.1, 2)
        ell = rng.uniform(0.5, 4.0, 2)
        kernel = kernel_two_sources(alpha, ell)
        assert np.linalg.norm(kernel) > 1e-6
        np.testing.assert_allclose(jacobian_alpha(alpha, ell) @ kernel, 0.0, atol=1e-12)
    aligned = kernel_two_sources([1.0, 1.0], [1.0, 2.0])  # eq. 22
    np.testing.assert_allclose(jacobian_alpha([1.0, 1.0], [1.0, 2.0]) @ aligned, 0.0, atol=1e-12)


def test_link_class_is_three_minus_rank() -> None:
    home = DEFAULT_SCENE.home.to_pose()
    for n, expected_class in [(1, 2), (2, 1), (3, 0)]:
        result = analyze_pose(SOURCES[:n], home)
        assert result.rank == n
        assert result.link_class == expected_class
        assert result.kernel.shape == (3, expected_class)


def test_determinant_matches_numpy_and_vanishes_on_the_circumscribed_circle() -> None:
    centre, radius = circumscribed_circle(SOURCES)
    for angle in np.linspace(0.0, 2 * math.pi, 13)[:-1]:
        on = centre + radius * np.array([math.cos(angle), math.sin(angle)])
        if np.min(np.linalg.norm(SOURCES - on, axis=1)) < 0.3:
            continue  # too close to a source to be meaningful
        pose = Pose2D(on[0], on[1], 0.4)
        alpha, ell = directions_and_distances(pose, SOURCES)
        det = determinant_three(alpha, ell)
        assert abs(det - np.linalg.det(jacobian_alpha(alpha, ell))) < 1e-12
        assert abs(det) < 1e-9
        assert singular_circle_distance(on, SOURCES) < 1e-9
        assert analyze_pose(SOURCES, pose).singular
    off = analyze_pose(SOURCES, DEFAULT_SCENE.home.to_pose())
    assert abs(off.determinant) > 0.1
    assert not off.singular
    assert off.singular_circle_distance_m > 1.0


def test_aligned_sources_have_no_circle() -> None:
    line = np.array([[0.0, 1.0], [1.0, 2.0], [2.0, 3.0]])
    assert circumscribed_circle(line) is None
    assert math.isclose(singular_circle_distance([1.0, 0.0], line), math.sqrt(2), rel_tol=1e-12)

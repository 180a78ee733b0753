"""Pose analysis of Section III: kernel of J_alpha, class of the virtual link, determinant and
the singular circle through three sources.

All angles alpha [rad] and distances ell [m] are those of the sources seen from the mic frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from service.control.features import jacobian_alpha
from service.control.law import pseudo_inverse
from service.errors import GeometryError
from service.geometry import as_points, directions_and_distances
from service.messages import FloatArray, Pose2D

DOF_NAMES = ("vx", "vy", "wz")


def kernel_basis(jacobian: FloatArray, rank_tolerance: float = 1e-9) -> FloatArray:
    """Orthonormal basis (3, 3 - rank) of Ker J: the motions that leave the features unchanged."""
    _, s, vt = np.linalg.svd(jacobian)
    rank = int(np.sum(s > rank_tolerance * max(float(s[0]), 1e-300)))
    return vt[rank:].T


def kernel_one_source(alpha: float, ell: float) -> FloatArray:
    """S1* (3, 2) (eq. 18): translation towards the source; rotation about it on a circle."""
    return np.array(
        [
            [math.cos(alpha), ell * math.sin(alpha)],
            [math.sin(alpha), -ell * math.cos(alpha)],
            [0.0, 1.0],
        ]
    )


def kernel_two_sources(alpha: npt.ArrayLike, ell: npt.ArrayLike) -> FloatArray:
    """S2* (3, 1) (eq. 21): motion along the circle through the two sources and M; when the two
    sources are aligned with M (alpha1 = alpha2) it becomes eq. 22, a translation towards them."""
    a1, a2 = np.asarray(alpha, dtype=float)
    l1, l2 = np.asarray(ell, dtype=float)
    if math.isclose(math.sin(a1 - a2), 0.0, abs_tol=1e-12):
        return np.array([[math.cos(a1)], [math.sin(a1)], [0.0]])
    return np.array(
        [
            [l1 * math.cos(a2) - l2 * math.cos(a1)],
            [l1 * math.sin(a2) - l2 * math.sin(a1)],
            [math.sin(a1 - a2)],
        ]
    )


def determinant_three(alpha: npt.ArrayLike, ell: npt.ArrayLike) -> float:
    """|J_alpha| for three sources (eq. 24)."""
    a = np.asarray(alpha, dtype=float)
    ln = np.asarray(ell, dtype=float)
    if a.shape != (3,) or ln.shape != (3,):
        raise GeometryError("the determinant of eq. 24 needs exactly three sources")
    return float(
        math.sin(a[0] - a[1]) / (ln[0] * ln[1])
        + math.sin(a[1] - a[2]) / (ln[1] * ln[2])
        + math.sin(a[2] - a[0]) / (ln[2] * ln[0])
    )


def circumscribed_circle(points: npt.ArrayLike) -> tuple[FloatArray, float] | None:
    """Centre (2,) [m] and radius [m] of the circle through three points; None if aligned."""
    p = as_points(points)
    if p.shape[0] != 3:
        raise GeometryError("a circumscribed circle needs exactly three points")
    (ax, ay), (bx, by), (cx, cy) = p
    det = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    scale = max(float(np.ptp(p[:, 0])), float(np.ptp(p[:, 1])), 1e-12)
    if abs(det) < 1e-12 * scale**2:
        return None
    a2, b2, c2 = ax**2 + ay**2, bx**2 + by**2, cx**2 + cy**2
    ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / det
    uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / det
    centre = np.array([ux, uy])
    return centre, float(np.hypot(ax - ux, ay - uy))


def singular_circle_distance(position: npt.ArrayLike, sources: npt.ArrayLike) -> float:
    """Distance [m] from a position (2,) to the circle through three sources (eqs. 25-26);
    for three aligned sources, the distance to their line."""
    m = np.asarray(position, dtype=float).reshape(2)
    p = as_points(sources)
    circle = circumscribed_circle(p)
    if circle is None:
        direction = p[-1] - p[0]
        normal = np.array([-direction[1], direction[0]]) / np.linalg.norm(direction)
        return float(abs((m - p[0]) @ normal))
    centre, radius = circle
    return float(abs(np.linalg.norm(m - centre) - radius))


@dataclass(frozen=True)
class PoseAnalysis:
    """What the sources let the robot control at one mic-frame pose."""

    n_sources: int
    rank: int
    link_class: int
    singular_values: tuple[float, ...]
    condition_number: float
    determinant: float | None
    singular_circle_distance_m: float | None
    kernel: FloatArray
    singular: bool

    def verdict(self) -> str:
        if self.rank == 3:
            return "all three DOF (vx, vy, wz) are controllable; the pose is unique"
        motions = "; ".join(
            " ".join(f"{c:+.3f} {n}" for c, n in zip(v, DOF_NAMES, strict=True) if abs(c) > 1e-9)
            for v in self.kernel.T
        )
        note = "singular configuration, " if self.singular else ""
        return (
            f"{note}{self.rank} DOF controllable; virtual link of class {self.link_class}: "
            f"the features do not change along {motions}"
        )


def analyze_pose(
    sources: npt.ArrayLike, pose: Pose2D, singular_tolerance_m: float = 0.05
) -> PoseAnalysis:
    """Rank, kernel, determinant and singular-circle distance of J_alpha at ``pose``."""
    p = as_points(sources)
    alpha, ell = directions_and_distances(pose, p)
    jac = jacobian_alpha(alpha, ell)
    inverse = pseudo_inverse(jac, rank_tolerance=1e-9)
    n = p.shape[0]
    det = determinant_three(alpha, ell) if n == 3 else None
    distance = singular_circle_distance([pose.x, pose.y], p) if n == 3 else None
    expected_rank = min(n, 3)
    singular = inverse.rank < expected_rank or (
        distance is not None and distance < singular_tolerance_m
    )
    return PoseAnalysis(
        n_sources=n,
        rank=inverse.rank,
        link_class=3 - inverse.rank,
        singular_values=tuple(float(v) for v in inverse.singular_values),
        condition_number=inverse.condition_number,
        determinant=det,
        singular_circle_distance_m=distance,
        kernel=kernel_basis(jac),
        singular=singular,
    )

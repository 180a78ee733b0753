"""World geometry of the microphone pair and static point sources (far and near field).

Frames: the world frame is planar (x, y) [m]; the mic frame F_M has its origin at the mid-point
of the microphones and x_M pointing at microphone 1 (Fig. 1 of the paper). Microphone 1 sits at
(+d/2, 0) and microphone 2 at (-d/2, 0) in F_M, so tau = t2 - t1 > 0 when a source is nearer
microphone 1.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from service.errors import GeometryError
from service.messages import FloatArray, Pose2D

SPEED_OF_SOUND = 343.0  # [m/s], dry air at 20 degC


class FieldModel(enum.Enum):
    """How an ideal TDOA is computed from geometry."""

    FAR = "far"  # tau = A cos(alpha), eq. (1)
    NEAR = "near"  # exact difference of distances / c


@dataclass(frozen=True)
class MicPair:
    """Two microphones ``spacing`` [m] apart; sound at ``speed_of_sound`` [m/s]."""

    spacing: float
    speed_of_sound: float = SPEED_OF_SOUND

    def __post_init__(self) -> None:
        for name in ("spacing", "speed_of_sound"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise GeometryError(f"{name} must be a positive finite number, got {value!r}")

    @property
    def max_tau(self) -> float:
        """A = d / c [s]: the largest possible |tau| (end-fire)."""
        return self.spacing / self.speed_of_sound


def as_points(points: npt.ArrayLike, name: str = "sources") -> FloatArray:
    """Validate world points as an (n, 2) float array with n >= 1 and finite values."""
    arr = np.asarray(points, dtype=float)
    if arr.ndim == 1 and arr.size == 2:
        arr = arr.reshape(1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0:
        raise GeometryError(f"{name} must be an (n >= 1, 2) array of (x, y) [m], got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"{name} contain NaN or Inf")
    return arr


def _check_pose(pose: Pose2D) -> None:
    if not pose.is_finite():
        raise GeometryError(f"pose must be finite, got {pose}")


def to_mic_frame(pose: Pose2D, points: npt.ArrayLike) -> FloatArray:
    """World points (n, 2) [m] -> their coordinates (n, 2) [m] in the mic frame at ``pose``."""
    _check_pose(pose)
    pts = as_points(points)
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    dx, dy = pts[:, 0] - pose.x, pts[:, 1] - pose.y
    return np.column_stack((c * dx + s * dy, -s * dx + c * dy))


def directions_and_distances(pose: Pose2D, sources: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """alpha (n,) [rad] in (-pi, pi] (eq. 6) and ell (n,) [m] of each source seen from ``pose``.

    alpha is in [0, pi] when the source lies in the front half plane (y_M >= 0).
    Raises GeometryError if a source coincides with the mic mid-point.
    """
    local = to_mic_frame(pose, sources)
    ell = np.hypot(local[:, 0], local[:, 1])
    if np.any(ell < 1e-9):
        raise GeometryError("a source coincides with the microphone mid-point")
    return np.arctan2(local[:, 1], local[:, 0]), ell


def ideal_tau(
    pose: Pose2D,
    sources: npt.ArrayLike,
    mics: MicPair,
    model: FieldModel = FieldModel.FAR,
) -> FloatArray:
    """Ideal TDOA (n,) [s] of each source at ``pose``; positive when nearer microphone 1."""
    if model is FieldModel.FAR:
        alpha, _ = directions_and_distances(pose, sources)
        return mics.max_tau * np.cos(alpha)
    local = to_mic_frame(pose, sources)
    half = mics.spacing / 2.0
    d1 = np.hypot(local[:, 0] - half, local[:, 1])
    d2 = np.hypot(local[:, 0] + half, local[:, 1])
    return (d2 - d1) / mics.speed_of_sound


def mic_positions(pose: Pose2D, mics: MicPair) -> FloatArray:
    """World positions (2, 2) [m] of microphone 1 (row 0) and microphone 2 (row 1)."""
    _check_pose(pose)
    half = mics.spacing / 2.0
    axis = np.array([math.cos(pose.theta), math.sin(pose.theta)])
    centre = np.array([pose.x, pose.y])
    return np.vstack((centre + half * axis, centre - half * axis))

"""Planar kinematics: the mounting of the mic frame on the robot base, the map G from a base
command to the mic frame's velocity and its inverse, the base-frame twist of a mic-frame
command (REP 103), and exact integrators for holonomic and unicycle bases.

Base frame F_B (REP 103): x forward, y left, z up. The mic frame F_M is fixed on the base at
``offset`` (x, y) [m] in F_B, its x_M axis at ``yaw`` [rad] from x_B. On most robots the two
microphones are ears, left and right: the microphone axis is the base's y axis. The default
mounting, yaw = -90 deg, puts microphone 1 on the right so that y_M = x_B points forward and the
sources in front of the robot have alpha in (0, pi).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from service.errors import GeometryError
from service.messages import FloatArray, Pose2D, Twist2D


class DriveModel(enum.Enum):
    """Which planar DOF a base can move."""

    HOLONOMIC = "holonomic"  # (vx, vy, wz)
    UNICYCLE = "unicycle"  # (v, wz): differential drive, no sideways motion


@numba.njit(cache=True, nogil=True)
def base_twist(
    vx: float, vy: float, w: float, cos_yaw: float, sin_yaw: float, offset_x: float,
    offset_y: float,
) -> tuple[float, float, float]:
    """The base-frame twist (linear_x, linear_y [m/s], angular_z [rad/s]) that moves the mic
    frame with u = (vx, vy [m/s], w [rad/s]) in F_M, for a mounting at yaw and offset (x, y)
    [m]: R(yaw) (vx, vy) minus the lever arm's w x offset. The control law's (compiled)."""
    return (cos_yaw * vx - sin_yaw * vy + w * offset_y,
            sin_yaw * vx + cos_yaw * vy - w * offset_x, w)


def _rot(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class Mounting:
    """Pose of the mic frame in the base frame: ``offset`` (x, y) [m], ``yaw`` [rad]."""

    offset_x: float = 0.0
    offset_y: float = 0.0
    yaw: float = -math.pi / 2

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.offset_x, self.offset_y, self.yaw)):
            raise GeometryError("mounting offset and yaw must be finite")

    def mic_pose(self, base: Pose2D) -> Pose2D:
        """World pose of the mic frame when the base is at ``base``."""
        off = _rot(base.theta) @ np.array([self.offset_x, self.offset_y])
        return Pose2D(base.x + off[0], base.y + off[1], base.theta + self.yaw)

    def base_pose(self, mic: Pose2D) -> Pose2D:
        """World pose of the base when the mic frame is at ``mic``."""
        theta = mic.theta - self.yaw
        off = _rot(theta) @ np.array([self.offset_x, self.offset_y])
        return Pose2D(mic.x - off[0], mic.y - off[1], theta)

    def base_to_mic_matrix(self, model: DriveModel = DriveModel.HOLONOMIC) -> FloatArray:
        """G (3, k): u_mic = G q, with q the base command ((vx, vy, wz) or (v, wz)) in F_B.

        The mic origin moves with v_B + w x offset (lever arm), expressed in F_M by R(yaw)^T.
        """
        r_t = _rot(self.yaw).T
        lever = np.array([-self.offset_y, self.offset_x])  # z x offset, per unit of w
        g = np.zeros((3, 3))
        g[:2, 0] = r_t @ np.array([1.0, 0.0])
        g[:2, 1] = r_t @ np.array([0.0, 1.0])
        g[:2, 2] = r_t @ lever
        g[2, 2] = 1.0
        return g if model is DriveModel.HOLONOMIC else g[:, [0, 2]]

    def mic_to_base(self, u: npt.ArrayLike, stamp: float = 0.0) -> Twist2D:
        """Base-frame twist that moves the mic frame with u = (vx, vy, wz) (3,) given in F_M."""
        vx, vy, w = np.asarray(u, dtype=np.float64).reshape(3).tolist()
        twist = base_twist(vx, vy, w, math.cos(self.yaw), math.sin(self.yaw),
                           float(self.offset_x), float(self.offset_y))
        return Twist2D(*twist, stamp)

    def base_to_mic(self, twist: Twist2D) -> FloatArray:
        """u = (vx, vy, wz) (3,) of the mic frame in F_M for a base-frame twist."""
        return self.base_to_mic_matrix() @ twist.as_array()


def integrate_body_twist(pose: Pose2D, vx: float, vy: float, wz: float, dt: float) -> Pose2D:
    """Pose after moving for ``dt`` [s] with constant body velocity (vx, vy, wz) in the frame of
    ``pose``; exact on SE(2) (the path is an arc)."""
    if not (dt >= 0 and math.isfinite(dt)):
        raise GeometryError(f"dt must be finite and >= 0, got {dt!r}")
    if not all(math.isfinite(v) for v in (vx, vy, wz)):
        raise GeometryError("velocity must be finite")
    phi = wz * dt
    if abs(phi) < 1e-9:
        dx, dy = vx * dt, vy * dt
    else:
        s, c1 = math.sin(phi), 1.0 - math.cos(phi)
        dx = (vx * s - vy * c1) / wz
        dy = (vx * c1 + vy * s) / wz
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    return Pose2D(pose.x + c * dx - s * dy, pose.y + s * dx + c * dy, pose.theta + phi)


def integrate_base(pose: Pose2D, twist: Twist2D, dt: float, model: DriveModel) -> Pose2D:
    """Advance a base pose by a base-frame twist; a unicycle ignores linear_y (it cannot slide)."""
    vy = twist.linear_y if model is DriveModel.HOLONOMIC else 0.0
    return integrate_body_twist(pose, twist.linear_x, vy, twist.angular_z, dt)


def wrap_angle(angle: float) -> float:
    """Angle [rad] wrapped to (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))

"""The simulated kinematic base: holonomic (vx, vy, wz) or unicycle (v, wz), exact SE(2)
integration (service.kinematics.integrate_base), the shared command governor.

It runs in lockstep with any clock: ``step(dt)`` advances its own ``time`` by ``dt``. Driven by
:class:`adapters.runner.AdapterRunner` it runs in real time on the monotonic clock. Its ``pose``
is the base in the world; ``mic_pose`` is the microphone frame through the ``Mounting``, which
is what a simulated room needs.
"""

from __future__ import annotations

import math
from typing import Any

from adapters.config import SimBaseConfig
from adapters.governor import CommandGovernor
from service.errors import GeometryError
from service.kinematics import DriveModel, Mounting, integrate_base, wrap_angle
from service.messages import Pose2D, Twist2D

ORIGIN = Pose2D(0.0, 0.0, 0.0)


def _pose_dict(pose: Pose2D) -> dict[str, float]:
    return {"x": pose.x, "y": pose.y, "theta": pose.theta}


class SimBase:
    """A perfect planar base. ``pose``: base frame in the world [m, m, rad]; ``time`` [s]."""

    def __init__(
        self,
        config: SimBaseConfig | None = None,
        *,
        start: Pose2D = ORIGIN,
        mounting: Mounting | None = None,
        start_time: float = 0.0,
    ) -> None:
        self.config = config or SimBaseConfig()
        if not (start.is_finite() and math.isfinite(start_time)):
            raise GeometryError("start pose and start time must be finite")
        self.mounting = mounting or Mounting()
        self.governor = CommandGovernor(self.config.governor, self.config.model)
        self._pose = start
        self._time = float(start_time)
        self.steps = 0

    @classmethod
    def at_mic_pose(
        cls,
        mic_pose: Pose2D,
        config: SimBaseConfig | None = None,
        *,
        mounting: Mounting | None = None,
        start_time: float = 0.0,
    ) -> SimBase:
        """A base placed so that its mic frame is at ``mic_pose`` (e.g. the scene's start)."""
        mounting = mounting or Mounting()
        return cls(
            config, start=mounting.base_pose(mic_pose), mounting=mounting, start_time=start_time
        )

    @property
    def model(self) -> DriveModel:
        return self.config.model

    @property
    def pose(self) -> Pose2D:
        """Base frame in the world (odom) frame."""
        return self._pose

    @property
    def mic_pose(self) -> Pose2D:
        """Microphone frame in the world, through the mounting."""
        return self.mounting.mic_pose(self._pose)

    @property
    def twist(self) -> Twist2D:
        """Twist applied over the last step, base frame [m/s, m/s, rad/s]."""
        return self.governor.current

    @property
    def time(self) -> float:
        return self._time

    def apply(self, twist: Twist2D, now: float) -> bool:
        """Latest command wins; False (and counted) if it is not finite."""
        return self.governor.command(twist, now)

    def step(self, dt: float) -> Pose2D:
        """Hold the governed twist for ``dt`` [s] (>= 0) and return the new base pose."""
        if not (math.isfinite(dt) and dt >= 0):
            raise GeometryError(f"dt must be finite and >= 0, got {dt!r}")
        twist = self.governor.update(self._time, dt)
        pose = integrate_base(self._pose, twist, dt, self.config.model)
        self._pose = Pose2D(pose.x, pose.y, wrap_angle(pose.theta))
        self._time += dt
        self.steps += 1
        return self._pose

    def state(self) -> dict[str, Any]:
        g = self.governor
        age = self._time - g.command_time if math.isfinite(g.command_time) else None
        return {
            "model": self.config.model.value,
            "time": self._time,
            "steps": self.steps,
            "base_pose": _pose_dict(self._pose),
            "mic_pose": _pose_dict(self.mic_pose),
            "twist": {k: getattr(self.twist, k) for k in ("linear_x", "linear_y", "angular_z")},
            "reason": g.reason.value,
            "command_time": g.command_time if math.isfinite(g.command_time) else None,
            "command_age": age,
            "rejected": g.rejected,
            "timeouts": g.timeouts,
        }

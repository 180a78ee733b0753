"""The default scene: the room, sources and poses of the paper's typical homing task (Fig. 3).

Room 4.55 x 3.55 x 2.5 m. Home of the mic frame M*(3.1, 1.75), theta* = 10 deg; start
M(2, 0.75), theta = -5 deg. The paper gives alpha* = (31, 85, 118) deg at the home but not the
source positions; we place the sources at 1.5, 1.5 and 2.0 m from the home along those
directions, inside the room, which gives alpha* = (31.0, 85.0, 118.0) deg to 0.01 deg:

    S1 (4.232, 2.734)   S2 (2.969, 3.244)   S3 (1.869, 3.326)   [m], height 1.2 m

All poses here are poses of the mic frame in the world (x, y [m], theta [rad] of x_M).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from service.messages import FloatArray, Pose2D


class PoseConfig(BaseModel):
    """A planar pose: x, y [m]; theta_deg [deg], counter-clockwise from the world x axis."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    x: float = Field(description="x of the pose in the world [m]")
    y: float = Field(description="y of the pose in the world [m]")
    theta_deg: float = Field(
        0.0, description="heading, counter-clockwise from the world x axis [deg]"
    )

    def to_pose(self) -> Pose2D:
        return Pose2D(self.x, self.y, math.radians(self.theta_deg))


class SceneConfig(BaseModel):
    """Room and static sources shared by the simulated room, the ideal loop and the experiments."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    room_size: tuple[float, float, float] = Field(
        (4.55, 3.55, 2.5), description="shoebox length x, width y, height z [m]"
    )
    sources: tuple[tuple[float, float], ...] = Field(
        ((4.232, 2.734), (2.969, 3.244), (1.869, 3.326)),
        description="source positions (x, y) [m] in the world, in identification order",
    )
    source_height: float = Field(1.2, gt=0, description="height of every source [m]")
    mic_height: float = Field(1.2, gt=0, description="height of the microphones [m]")
    home: PoseConfig = Field(
        PoseConfig(x=3.1, y=1.75, theta_deg=10.0), description="mic-frame home pose"
    )
    start: PoseConfig = Field(
        PoseConfig(x=2.0, y=0.75, theta_deg=-5.0), description="mic-frame start pose"
    )

    @field_validator("room_size")
    @classmethod
    def _positive_room(cls, size: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(math.isfinite(v) and v > 0 for v in size):
            raise ValueError("room dimensions must be positive [m]")
        return size

    @field_validator("sources")
    @classmethod
    def _finite_sources(cls, sources: tuple[tuple[float, float], ...]) -> tuple:
        if len(sources) == 0:
            raise ValueError("at least one source is needed")
        if not all(math.isfinite(v) for s in sources for v in s):
            raise ValueError("source positions must be finite [m]")
        return sources

    def source_array(self) -> FloatArray:
        """(n_sources, 2) float [m]."""
        return np.array(self.sources, dtype=float)


DEFAULT_SCENE = SceneConfig()

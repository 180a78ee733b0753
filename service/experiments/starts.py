"""Start poses of the campaigns: uniform over the room, sources kept in the front half plane.

With two microphones tau(alpha) = tau(-alpha): the sources must stay on one side of the mic
axis (alpha in (0, pi), i.e. y_M > 0 in the mic frame). Fig. 4 of the paper draws the start
positions uniformly and picks theta in -30..30 deg so that every source is in front. Here:
positions come from a scrambled Halton sequence (seeded: uniform coverage without clumps),
are kept only if they respect the wall / source / home margins and some theta in the range
keeps every source at least ``axis_margin_deg`` off the mic axis; theta is then drawn
uniformly in that feasible interval.

Unicycle protocol: a differential-drive base can only reach a home that lies on its forward
axis with its heading (Brockett's condition, docs/control.md), so its starts lie on the home's
forward line, behind or ahead of the home, with the home heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import qmc

from service.kinematics import Mounting
from service.messages import FloatArray, Pose2D


@dataclass(frozen=True)
class StartArea:
    """Where start poses may lie: room (x, y) size [m], margins [m] of the mic-frame origin to
    the walls, to every source and to the home, the largest y [m] (the test area is the half of
    the room that faces the sources), heading range [deg], and the smallest angle [deg] between
    a source and the mic axis."""

    room_xy: tuple[float, float] = (4.55, 3.55)
    wall_margin_m: float = 0.35
    source_margin_m: float = 0.6
    home_margin_m: float = 0.3
    max_y_m: float = 2.25
    theta_range_deg: tuple[float, float] = (-30.0, 30.0)
    axis_margin_deg: float = 20.0


def feasible_headings(
    position: FloatArray, sources: FloatArray, area: StartArea
) -> tuple[float, float] | None:
    """Interval [lo, hi] [deg] of theta in the area's range for which every source has alpha
    in [margin, 180 - margin] deg at ``position`` (2,) [m]; None if empty."""
    d = sources - np.asarray(position)[None, :]
    bearing = np.degrees(np.arctan2(d[:, 1], d[:, 0]))  # world direction of each source
    # alpha_i = bearing_i - theta in [m, 180 - m]  <=>  theta in [b_i - 180 + m, b_i - m]
    m = area.axis_margin_deg
    lo = max(area.theta_range_deg[0], float(np.max(bearing)) - 180.0 + m)
    hi = min(area.theta_range_deg[1], float(np.min(bearing)) - m)
    return (lo, hi) if lo <= hi else None


def _position_ok(p: FloatArray, sources: FloatArray, home: Pose2D, area: StartArea) -> bool:
    w = area.wall_margin_m
    top = min(area.room_xy[1] - w, area.max_y_m)
    inside = w <= p[0] <= area.room_xy[0] - w and w <= p[1] <= top
    far_sources = np.min(np.linalg.norm(sources - p[None, :], axis=1)) >= area.source_margin_m
    far_home = math.hypot(p[0] - home.x, p[1] - home.y) >= area.home_margin_m
    return bool(inside and far_sources and far_home)


def uniform_starts(
    n: int, sources: FloatArray, home: Pose2D, seed: int, area: StartArea | None = None
) -> list[Pose2D]:
    """``n`` mic-frame start poses (see the module docstring), deterministic for ``seed``."""
    area = area or StartArea()
    halton = qmc.Halton(d=3, scramble=True, seed=seed)
    starts: list[Pose2D] = []
    while len(starts) < n:
        for x, y, u in halton.random(256):
            p = np.array([x * area.room_xy[0], y * area.room_xy[1]])
            interval = feasible_headings(p, sources, area) if _position_ok(
                p, sources, home, area) else None
            if interval is None:
                continue
            theta = interval[0] + u * (interval[1] - interval[0])
            starts.append(Pose2D(float(p[0]), float(p[1]), math.radians(round(theta, 1))))
            if len(starts) == n:
                break
    return starts


def forward_line_starts(
    home: Pose2D, offsets_m: FloatArray, mounting: Mounting | None = None
) -> list[Pose2D]:
    """Mic-frame starts whose base sits ``offsets_m`` (k,) [m] along the home base's forward
    axis (negative = behind), with the home heading: the homes a unicycle can reach."""
    mounting = mounting or Mounting()
    base = mounting.base_pose(home)
    c, s = math.cos(base.theta), math.sin(base.theta)
    return [
        mounting.mic_pose(Pose2D(float(base.x + r * c), float(base.y + r * s), base.theta))
        for r in np.asarray(offsets_m, dtype=float)
    ]

"""The style every figure follows, and the demo's figure (matplotlib, Agg backend: no screen).

One convention for every top view: x, y [m] in the world frame, equal aspect, the room's outline;
sources S1, S2, ... as stars, each in its own colour (``source_colour``), which its curves in
other panels share; the start in blue and the home in green, each with an arrow along x_M
(towards microphone 1: the pose's theta); the path in the start's colour. Times are in [s],
TDOAs in [µs], headings in [deg] and angular rates in [deg/s]. Legends sit outside the axes,
where they hide no data.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from service.messages import Pose2D

DPI = 90
START_COLOUR = "tab:blue"
HOME_COLOUR = "tab:green"
FAILURE_COLOUR = "tab:red"
# none of them blue, green or red (start, home, failure)
SOURCE_COLOURS = ("tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
ARROW_M = 0.25  # length of a pose's x_M arrow [m]


def source_colour(index: int) -> str:
    """Colour of source S{index + 1} (``index`` from 0) in every figure."""
    return SOURCE_COLOURS[index % len(SOURCE_COLOURS)]


def save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG at ``path`` and close it."""
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def legend_outside(ax: Axes, **options: Any) -> None:
    """The legend of ``ax`` to the right of it, outside the data area."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=8,
              **options)


def draw_pose(ax: Axes, pose: Pose2D, colour: str, label: str | None = None) -> None:
    """A mic-frame pose: a dot at (x, y) [m] and an arrow along x_M."""
    ax.plot(pose.x, pose.y, "o", color=colour, ms=6, label=label)
    ax.arrow(pose.x, pose.y, ARROW_M * math.cos(pose.theta), ARROW_M * math.sin(pose.theta),
             head_width=0.06, color=colour, length_includes_head=True)


def draw_room(ax: Axes, room_xy: tuple[float, float], sources: Any, home: Pose2D) -> None:
    """Room outline (width, depth [m]), sources (k, 2) [m] as stars S1.. and the home."""
    ax.add_patch(plt.Rectangle((0, 0), *room_xy, fill=False, lw=1.2, color="0.3"))
    for i, (x, y) in enumerate(sources):
        ax.plot(x, y, "*", color=source_colour(i), ms=13, label=f"S{i + 1}")
        ax.annotate(f"S{i + 1}", (x, y), textcoords="offset points", xytext=(5, 5), fontsize=8)
    draw_pose(ax, home, HOME_COLOUR, "home")
    ax.set_xlim(-0.1, room_xy[0] + 0.1)
    ax.set_ylim(-0.1, room_xy[1] + 0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def demo_trajectory(result: Any, settings: Any, start: Pose2D) -> Figure:
    """Top view of the demo: room, sources, start, home and the mic-frame path."""
    scene = settings.scene
    fig, ax = plt.subplots(figsize=(7.4, 5.2))
    draw_room(ax, (scene.room_size[0], scene.room_size[1]), scene.sources, scene.home.to_pose())
    draw_pose(ax, start, START_COLOUR, "start")
    if result.trajectory:
        xs = [p[1] for p in result.trajectory]
        ys = [p[2] for p in result.trajectory]
        ax.plot(xs, ys, "-", color=START_COLOUR, lw=1.5, label="mic-frame path")
    verdict = "converged" if result.converged else "did not converge"
    ax.set_title(
        f"aural-servo demo, gamma = {settings.absorption}, {settings.model.value}: {verdict}\n"
        f"final error {result.final_position_error_m * 100:.1f} cm, "
        f"{result.final_heading_error_deg:.2f} deg; arrows: x_M, towards microphone 1",
        fontsize=9,
    )
    legend_outside(ax)
    return fig


def plot_demo_trajectory(result: Any, settings: Any, start: Pose2D, out_dir: Path) -> Path:
    """The demo's top view written to ``out_dir``/demo_trajectory.png; returns its path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return save(demo_trajectory(result, settings, start), out_dir / "demo_trajectory.png")

"""Figures of the demo (matplotlib, Agg backend: no screen needed)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from service.messages import Pose2D


def plot_demo_trajectory(result: Any, settings: Any, start: Pose2D, out_dir: Path) -> Path:
    """Top view of the room: sources, start, home and the mic-frame path; returns the PNG path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    scene = settings.scene
    fig, ax = plt.subplots(figsize=(6.4, 5.2), dpi=100)
    width, depth = scene.room_size[0], scene.room_size[1]
    ax.add_patch(plt.Rectangle((0, 0), width, depth, fill=False, lw=1.5, color="0.3"))
    for i, (x, y) in enumerate(scene.sources, start=1):
        ax.plot(x, y, "r*", ms=14)
        ax.annotate(f"S{i}", (x, y), textcoords="offset points", xytext=(6, 6))
    if result.trajectory:
        xs = [p[1] for p in result.trajectory]
        ys = [p[2] for p in result.trajectory]
        ax.plot(xs, ys, "-", color="tab:blue", lw=1.5, label="mic frame path")
    home = scene.home.to_pose()
    for pose, colour, label in ((start, "tab:green", "start"), (home, "k", "home")):
        ax.plot(pose.x, pose.y, "o", color=colour, label=label)
        # the arrow shows y_M, the robot's forward direction with the default mounting
        ax.arrow(
            pose.x,
            pose.y,
            0.25 * -math.sin(pose.theta),
            0.25 * math.cos(pose.theta),
            head_width=0.05,
            color=colour,
        )
    verdict = "converged" if result.converged else "did not converge"
    ax.set_title(
        f"aural-servo demo, gamma = {settings.absorption}, {settings.model.value}: {verdict}\n"
        f"final error {result.final_position_error_m * 100:.1f} cm, "
        f"{result.final_heading_error_deg:.2f} deg"
    )
    ax.set_xlim(-0.1, width + 0.1)
    ax.set_ylim(-0.1, depth + 0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="lower right")
    path = out_dir / "demo_trajectory.png"
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path

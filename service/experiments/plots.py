"""Figures of the experiments (matplotlib, Agg backend, small PNGs).

Poses are mic-frame poses in the world (x, y [m], theta [rad]); an arrow shows x_M (towards
microphone 1) at the start and at the home.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes

from service.messages import FloatArray, Pose2D

DPI = 90


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def draw_room(ax: Axes, room_xy: tuple[float, float], sources: FloatArray, home: Pose2D) -> None:
    """Room outline, sources S1.. (stars) and the home (mic axis as an arrow)."""
    ax.add_patch(plt.Rectangle((0, 0), *room_xy, fill=False, lw=1.2, color="k"))
    for i, (x, y) in enumerate(sources):
        ax.plot(x, y, "*", color="tab:orange", ms=12)
        ax.annotate(f"S{i + 1}", (x, y), textcoords="offset points", xytext=(5, 5), fontsize=8)
    draw_pose(ax, home, "tab:green", "home")
    ax.set_xlim(-0.1, room_xy[0] + 0.1)
    ax.set_ylim(-0.1, room_xy[1] + 0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def draw_pose(ax: Axes, pose: Pose2D, color: str, label: str | None = None) -> None:
    ax.plot(pose.x, pose.y, "o", color=color, ms=6, label=label)
    ax.arrow(pose.x, pose.y, 0.25 * math.cos(pose.theta), 0.25 * math.sin(pose.theta),
             head_width=0.06, color=color, length_includes_head=True)


def trajectory_figure(
    path: Path, room_xy: tuple[float, float], sources: FloatArray, home: Pose2D,
    start: Pose2D, times: FloatArray, poses: FloatArray, error_us: FloatArray,
    twists: FloatArray, title: str,
) -> Path:
    """Fig. 3: (a) trajectory in the room, (b) ||tau - tau*|| [us] over time (log),
    (c) base-frame velocities. poses (T, 3); error_us (T,); twists (T, 3)."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    ax = axes[0]
    draw_room(ax, room_xy, sources, home)
    draw_pose(ax, start, "tab:blue", "start")
    ax.plot(poses[:, 0], poses[:, 1], "-", color="tab:blue", lw=1.2)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title, fontsize=9)
    axes[1].semilogy(times, np.maximum(error_us, 1e-2))
    axes[1].set_xlabel("time [s]")
    axes[1].set_ylabel("||tau - tau*|| [us]")
    axes[1].grid(True, which="both", alpha=0.3)
    for k, name in enumerate(("v_x [m/s]", "v_y [m/s]", "w_z [rad/s]")):
        axes[2].plot(times, twists[:, k], lw=0.8, label=name)
    axes[2].set_xlabel("time [s]")
    axes[2].set_ylabel("base twist")
    axes[2].legend(fontsize=8)
    axes[2].grid(True, alpha=0.3)
    return _save(fig, path)


def success_map_figure(
    path: Path, room_xy: tuple[float, float], sources: FloatArray, home: Pose2D,
    panels: Sequence[tuple[str, FloatArray, FloatArray]], ncols: int = 2,
) -> Path:
    """Fig. 4: one panel per condition (title, starts (k, 3), success (k,) bool):
    success O, failure X at the start positions."""
    nrows = math.ceil(len(panels) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 4.2 * nrows), squeeze=False)
    for ax, (title, starts, success) in zip(axes.flat, panels, strict=False):
        draw_room(ax, room_xy, sources, home)
        ok = np.asarray(success, dtype=bool)
        ax.plot(starts[ok, 0], starts[ok, 1], "o", mfc="none", color="tab:blue", ms=6)
        ax.plot(starts[~ok, 0], starts[~ok, 1], "x", color="tab:red", ms=7, mew=2)
        ax.set_title(f"{title}: {ok.sum()}/{ok.size} succeed", fontsize=9)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    return _save(fig, path)


def strategies_figure(
    path: Path, room_xy: tuple[float, float], sources: FloatArray, home: Pose2D,
    start: Pose2D, curves: Sequence[tuple[str, FloatArray, FloatArray | None]],
) -> Path:
    """Fig. 5: trajectories (label, acoustic poses (T, 3), ideal poses (T, 3) or None)."""
    fig, ax = plt.subplots(figsize=(6.5, 5.2))
    draw_room(ax, room_xy, sources, home)
    draw_pose(ax, start, "tab:blue", "start")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"][3:]
    for (label, poses, ideal), color in zip(curves, colors, strict=False):
        ax.plot(poses[:, 0], poses[:, 1], "-", color=color, lw=1.3, label=label)
        if ideal is not None:
            ax.plot(ideal[:, 0], ideal[:, 1], ":", color=color, lw=1.0)
    ax.legend(fontsize=8, loc="lower right")
    ax.set_title("solid: acoustic loop; dotted: ideal features", fontsize=9)
    return _save(fig, path)


def distance_figure(
    path: Path, times: FloatArray, estimated: FloatArray, true: FloatArray,
    desired: FloatArray,
) -> Path:
    """Online ell estimate (T, n) vs the true ell (T, n) and ell* (n,) [m] over time."""
    n = estimated.shape[1]
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 3.3), squeeze=False)
    for i, ax in enumerate(axes[0]):
        ax.plot(times, estimated[:, i], label="online estimate")
        ax.plot(times, true[:, i], "--", label="true")
        ax.axhline(desired[i], color="gray", ls=":", label="ell* (home)")
        ax.set_title(f"S{i + 1}", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("ell [m]")
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=8)
    return _save(fig, path)


def tau_error_figure(
    path: Path, times: FloatArray, error_us: FloatArray, title: str
) -> Path:
    """Measured minus true tau (T, n) [us] over time: what a hard room does to the tracker."""
    fig, ax = plt.subplots(figsize=(7, 3.3))
    for i in range(error_us.shape[1]):
        ax.plot(times, error_us[:, i], lw=0.8, label=f"S{i + 1}")
    ax.axhline(62.5, color="gray", ls=":", lw=0.8)
    ax.axhline(-62.5, color="gray", ls=":", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tau - tau_true [us]")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    return _save(fig, path)

"""Figures of the experiments (matplotlib, Agg backend, small PNGs), in the style of
``service.plots``: poses are mic-frame poses in the world (x, y [m], theta [rad]) drawn with an
arrow along x_M (towards microphone 1); each source keeps its colour in every panel.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from service.messages import FloatArray, Pose2D
from service.plots import (
    FAILURE_COLOUR,
    START_COLOUR,
    draw_pose,
    draw_room,
    legend_outside,
    save,
    source_colour,
)

ONE_SAMPLE_US = 62.5  # one sample at 16 kHz [µs]
STRATEGY_COLOURS = ("tab:red", "black", "tab:gray", "darkgoldenrod")  # no source's colour


def trajectory(
    room_xy: tuple[float, float], sources: FloatArray, home: Pose2D, start: Pose2D,
    times: FloatArray, poses: FloatArray, error_us: FloatArray, twists: FloatArray, title: str,
) -> Figure:
    """Fig. 3: (a) trajectory in the room, (b) ||tau - tau*|| [µs] over time (log),
    (c) base-frame velocities: linear [m/s] on the left axis, angular [deg/s] on the right.
    poses (T, 3); error_us (T,); twists (T, 3) [m/s, m/s, rad/s]."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    ax = axes[0]
    draw_room(ax, room_xy, sources, home)
    draw_pose(ax, start, START_COLOUR, "start")
    ax.plot(poses[:, 0], poses[:, 1], "-", color=START_COLOUR, lw=1.2, label="path")
    legend_outside(ax)
    ax.set_title(title, fontsize=9)
    axes[1].semilogy(times, np.maximum(error_us, 1e-2))
    axes[1].set_xlabel("time [s]")
    axes[1].set_ylabel("||tau - tau*|| [µs]")
    axes[1].grid(True, which="both", alpha=0.3)
    linear = axes[2]
    linear.plot(times, twists[:, 0], lw=0.8, color="black", label="v_x [m/s]")
    linear.plot(times, twists[:, 1], lw=0.8, color="0.55", label="v_y [m/s]")
    linear.set_xlabel("time [s]")
    linear.set_ylabel("linear velocity [m/s]")
    linear.grid(True, alpha=0.3)
    angular = linear.twinx()
    angular.plot(times, np.degrees(twists[:, 2]), lw=0.8, color="tab:red", label="w_z [deg/s]")
    angular.set_ylabel("angular velocity [deg/s]")
    lines = linear.get_lines() + angular.get_lines()
    linear.legend(lines, [line.get_label() for line in lines], loc="upper center",
                  bbox_to_anchor=(0.5, -0.15), ncol=3, fontsize=8)
    fig.tight_layout()
    return fig


def trajectory_figure(path: Path, *args: Any, **kwargs: Any) -> Path:
    """Fig. 3 (``trajectory``) written to ``path``."""
    return save(trajectory(*args, **kwargs), path)


def success_map(
    room_xy: tuple[float, float], sources: FloatArray, home: Pose2D,
    panels: Sequence[tuple[str, FloatArray, FloatArray]], ncols: int = 2,
) -> Figure:
    """Fig. 4: one panel per condition (title, starts (k, 3), success (k,) bool):
    success O, failure X at the start positions; one legend below the panels."""
    nrows = math.ceil(len(panels) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 4.2 * nrows), squeeze=False)
    for ax, (title, starts, success) in zip(axes.flat, panels, strict=False):
        draw_room(ax, room_xy, sources, home)
        ok = np.asarray(success, dtype=bool)
        ax.plot(starts[ok, 0], starts[ok, 1], "o", mfc="none", color=START_COLOUR, ms=6)
        ax.plot(starts[~ok, 0], starts[~ok, 1], "x", color=FAILURE_COLOUR, ms=7, mew=2)
        ax.set_title(f"{title}: {ok.sum()}/{ok.size} succeed", fontsize=9)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    first = axes.flat[0]
    handles, labels = first.get_legend_handles_labels()
    handles += [
        Line2D([], [], ls="none", marker="o", mfc="none", color=START_COLOUR, ms=6),
        Line2D([], [], ls="none", marker="x", color=FAILURE_COLOUR, ms=7, mew=2),
    ]
    labels += ["start: homed", "start: failed"]
    fig.tight_layout(rect=(0, 0.08 / nrows, 1, 1))
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8,
               frameon=False)
    return fig


def success_map_figure(path: Path, *args: Any, **kwargs: Any) -> Path:
    """Fig. 4 (``success_map``) written to ``path``."""
    return save(success_map(*args, **kwargs), path)


def strategies_figure(
    path: Path, room_xy: tuple[float, float], sources: FloatArray, home: Pose2D,
    start: Pose2D, curves: Sequence[tuple[str, FloatArray, FloatArray | None]],
) -> Path:
    """Fig. 5: trajectories (label, acoustic poses (T, 3), ideal poses (T, 3) or None)."""
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    draw_room(ax, room_xy, sources, home)
    draw_pose(ax, start, START_COLOUR, "start")
    for (label, poses, ideal), colour in zip(curves, STRATEGY_COLOURS, strict=False):
        ax.plot(poses[:, 0], poses[:, 1], "-", color=colour, lw=1.3, label=label)
        if ideal is not None:
            ax.plot(ideal[:, 0], ideal[:, 1], ":", color=colour, lw=1.0)
    legend_outside(ax)
    ax.set_title("solid: acoustic loop; dotted: ideal features", fontsize=9)
    return save(fig, path)


def distance_figure(
    path: Path, times: FloatArray, estimated: FloatArray, true: FloatArray,
    desired: FloatArray,
) -> Path:
    """Online ell estimate (T, n) vs the true ell (T, n) and ell* (n,) [m] over time, one panel
    per source in its colour."""
    n = estimated.shape[1]
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 3.3), squeeze=False)
    for i, ax in enumerate(axes[0]):
        ax.plot(times, estimated[:, i], color=source_colour(i), label="online estimate")
        ax.plot(times, true[:, i], "--", color="0.2", label="true")
        ax.axhline(desired[i], color="gray", ls=":", label="ell* (home)")
        ax.set_title(f"S{i + 1}", fontsize=9, color=source_colour(i))
        ax.set_xlabel("time [s]")
        ax.set_ylabel("ell [m]")
        ax.grid(True, alpha=0.3)
    axes[0][-1].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    fig.tight_layout()
    return save(fig, path)


def tau_error(times: FloatArray, error_us: FloatArray, title: str) -> Figure:
    """Measured minus true tau (T, n) [µs] over time, each source in its colour, with the
    one-sample band: what a hard room does to the tracker."""
    fig, ax = plt.subplots(figsize=(8, 3.3))
    for i in range(error_us.shape[1]):
        ax.plot(times, error_us[:, i], lw=0.8, color=source_colour(i), label=f"S{i + 1}")
    ax.axhline(ONE_SAMPLE_US, color="gray", ls=":", lw=0.8, label="± one sample")
    ax.axhline(-ONE_SAMPLE_US, color="gray", ls=":", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("tau - tau_true [µs]")
    ax.set_title(title, fontsize=9)
    legend_outside(ax)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def tau_error_figure(path: Path, *args: Any, **kwargs: Any) -> Path:
    """``tau_error`` written to ``path``."""
    return save(tau_error(*args, **kwargs), path)

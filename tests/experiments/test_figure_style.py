"""Every figure follows one style (service.plots): each source keeps its colour in every
panel, poses point along x_M in the demo's figure as in the experiments', Fig. 4's legend hides
no start, and angular rates are in degrees per second."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrow

from service.experiments import plots as experiment_plots
from service.kinematics import DriveModel
from service.messages import Pose2D
from service.plots import HOME_COLOUR, demo_trajectory, source_colour
from service.scene import DEFAULT_SCENE

ROOM = (4.55, 3.55)
SOURCES = np.array([[0.6, 3.2], [2.3, 3.3], [4.0, 3.1]])
HOME = Pose2D(3.1, 1.75, math.radians(10.0))
START = Pose2D(2.0, 0.75, math.radians(-5.0))


def _star_colours(fig: Figure) -> list[tuple[float, ...]]:
    ax = fig.axes[0]
    return [to_rgba(line.get_color()) for line in ax.get_lines() if line.get_marker() == "*"]


def _arrow_directions(fig: Figure, colour: str, pose: Pose2D) -> list[float]:
    """Angles [rad] of the arrows drawn in ``colour`` from ``pose`` on the first axes: from
    the pose to the arrow's vertex farthest from it (the tip)."""
    angles = []
    for patch in fig.axes[0].patches:
        if isinstance(patch, FancyArrow) and patch.get_facecolor() == to_rgba(colour):
            offsets = patch.get_xy() - (pose.x, pose.y)
            tip = offsets[np.argmax(np.hypot(offsets[:, 0], offsets[:, 1]))]
            angles.append(math.atan2(tip[1], tip[0]))
    return angles


def _demo_figure() -> Figure:
    result = SimpleNamespace(trajectory=[(0.0, 2.0, 0.8, 0.0), (1.0, 2.5, 1.2, 0.1)],
                             converged=True, final_position_error_m=0.01,
                             final_heading_error_deg=0.5)
    settings = SimpleNamespace(scene=DEFAULT_SCENE, absorption=0.9, model=DriveModel.HOLONOMIC)
    return demo_trajectory(result, settings, DEFAULT_SCENE.start.to_pose())


def test_each_source_has_one_colour_in_every_figure() -> None:
    expected = [to_rgba(source_colour(i)) for i in range(3)]
    starts = np.array([[1.0, 1.0, 0.0], [2.0, 1.5, 0.0]])
    fig4 = experiment_plots.success_map(ROOM, SOURCES, HOME, [("g 0.9", starts, [True, False])])
    assert _star_colours(fig4) == expected
    assert _star_colours(_demo_figure()) == expected[: len(DEFAULT_SCENE.sources)]
    times = np.linspace(0, 1, 5)
    tau = experiment_plots.tau_error(times, np.zeros((5, 3)), "t")
    curves = [to_rgba(line.get_color()) for line in tau.axes[0].get_lines()[:3]]
    assert curves == expected


def test_the_demo_and_the_experiments_draw_the_home_along_x_m() -> None:
    home = DEFAULT_SCENE.home.to_pose()
    demo = _arrow_directions(_demo_figure(), HOME_COLOUR, home)
    fig4 = experiment_plots.success_map(ROOM, SOURCES, HOME, [("a", np.zeros((0, 3)), [])])
    assert demo and math.isclose(demo[0], home.theta, abs_tol=1e-6), (demo, home.theta)
    assert math.isclose(_arrow_directions(fig4, HOME_COLOUR, HOME)[0], HOME.theta, abs_tol=1e-6)


def test_fig4_legend_hides_no_start() -> None:
    rng = np.random.default_rng(0)
    starts = np.column_stack([rng.uniform(0.2, 4.3, 60), rng.uniform(0.2, 3.3, 60), np.zeros(60)])
    panels = [(name, starts, rng.random(60) < 0.7) for name in ("a", "b", "c", "d")]
    fig = experiment_plots.success_map(ROOM, SOURCES, HOME, panels)
    fig.canvas.draw()
    legend = fig.legends[0].get_window_extent()
    labels = [text.get_text() for text in fig.legends[0].get_texts()]
    assert {"start: homed", "start: failed", "home", "S1"} <= set(labels)
    for ax in fig.axes[:4]:
        assert not legend.overlaps(ax.get_window_extent()), "the legend covers a panel"
        points = ax.transData.transform(starts[:, :2])
        assert not any(legend.contains(x, y) for x, y in points)


def test_angular_rate_is_plotted_in_degrees_per_second() -> None:
    times = np.linspace(0.0, 2.0, 21)
    twists = np.column_stack([0.1 * times, -0.05 * times, 0.3 * np.sin(times)])  # w_z [rad/s]
    fig = experiment_plots.trajectory(ROOM, SOURCES, HOME, START, times,
                                      np.tile([2.0, 0.75, 0.0], (21, 1)), np.ones(21),
                                      twists, "Fig. 3")
    angular = next(ax for ax in fig.axes if ax.get_ylabel() == "angular velocity [deg/s]")
    np.testing.assert_allclose(angular.get_lines()[0].get_ydata(), np.degrees(twists[:, 2]))

"""The simulated kinematic base as a plain object in lockstep with a simulation clock."""

from __future__ import annotations

import math

import pytest

from adapters.base import BaseAdapter
from adapters.config import GovernorConfig, LimitsConfig, SimBaseConfig
from adapters.sim_base import SimBase
from service.errors import GeometryError
from service.kinematics import DriveModel, Mounting, integrate_body_twist, wrap_angle
from service.messages import Pose2D, Twist2D

FAST = LimitsConfig(max_accel_linear_x=1e9, max_accel_linear_y=1e9, max_accel_angular_z=1e9)


def sim(model: DriveModel, timeout: float = 10.0, **kwargs: object) -> SimBase:
    governor = GovernorConfig(command_timeout_s=timeout, limits=FAST)
    return SimBase(SimBaseConfig(model=model, governor=governor), **kwargs)


def _close(a: Pose2D, b: Pose2D, tol: float = 1e-9) -> bool:
    return math.hypot(a.x - b.x, a.y - b.y) <= tol and abs(wrap_angle(a.theta - b.theta)) <= tol


@pytest.mark.parametrize(
    ("model", "vy_expected"), [(DriveModel.HOLONOMIC, 0.1), (DriveModel.UNICYCLE, 0.0)]
)
def test_constant_twist_follows_the_exact_arc(model: DriveModel, vy_expected: float) -> None:
    start = Pose2D(1.0, 2.0, 0.3)
    base = sim(model, start=start)
    base.apply(Twist2D(0.2, 0.1, 0.5), now=0.0)
    for _ in range(200):
        base.step(0.01)
    expected = integrate_body_twist(start, 0.2, vy_expected, 0.5, 2.0)
    assert _close(base.pose, expected, 1e-9), (base.pose, expected)
    assert base.time == pytest.approx(2.0) and base.steps == 200


def test_lockstep_timeout_is_on_the_simulation_clock() -> None:
    base = sim(DriveModel.HOLONOMIC, timeout=0.5)
    base.apply(Twist2D(0.4, 0.0, 0.0), now=base.time)
    for _ in range(100):  # 1 s of simulated time, much faster than real time
        base.step(0.01)
    assert base.pose.x == pytest.approx(0.4 * 0.5, abs=1e-12)
    assert base.twist == Twist2D.zero() and base.state()["reason"] == "timeout"


def test_mic_pose_is_the_mounting_of_the_base_pose() -> None:
    mounting = Mounting(offset_x=0.1, offset_y=-0.05, yaw=-math.pi / 2)
    mic_start = Pose2D(2.0, 0.75, math.radians(-5.0))
    base = SimBase.at_mic_pose(mic_start, mounting=mounting)
    assert _close(base.mic_pose, mic_start, 1e-12)
    base.apply(Twist2D(0.2, 0.0, 0.6), now=0.0)
    for _ in range(50):
        base.step(0.02)
    assert _close(base.mic_pose, mounting.mic_pose(base.pose), 1e-12)
    assert base.state()["mic_pose"]["x"] == pytest.approx(base.mic_pose.x)


def test_sim_base_follows_the_adapter_protocol_and_refuses_bad_steps() -> None:
    base = SimBase()
    assert isinstance(base, BaseAdapter)
    assert not base.apply(Twist2D(math.nan, 0.0, 0.0), now=0.0)
    base.step(0.02)
    assert base.pose == Pose2D(0.0, 0.0, 0.0) and base.state()["rejected"] == 1
    for dt in (-0.01, math.nan, math.inf):
        with pytest.raises(GeometryError):
            base.step(dt)
    with pytest.raises(GeometryError):
        SimBase(start=Pose2D(math.nan, 0.0, 0.0))

"""The command governor: timeout, saturation that keeps direction, acceleration limits,
non-finite commands refused, unicycle sideways motion dropped."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adapters.config import GovernorConfig, LimitsConfig
from adapters.governor import CommandGovernor, Reason
from service.kinematics import DriveModel
from service.messages import Twist2D

FAST = LimitsConfig(max_accel_linear_x=1e9, max_accel_linear_y=1e9, max_accel_angular_z=1e9)


def governor(
    limits: LimitsConfig = FAST,
    timeout: float = 0.5,
    model: DriveModel = DriveModel.HOLONOMIC,
) -> CommandGovernor:
    return CommandGovernor(GovernorConfig(command_timeout_s=timeout, limits=limits), model)


def test_stops_before_moving_on_a_command_older_than_the_timeout() -> None:
    g = governor()
    g.command(Twist2D(0.2, 0.0, 0.0), now=0.0)
    dt, moving = 0.02, []
    for k in range(60):
        moving.append(g.update(k * dt, dt).linear_x != 0.0)
    # a period [k dt, (k + 1) dt] is driven only while (k + 1) dt <= 0.5 s
    assert moving == [True] * 25 + [False] * 35
    assert g.reason is Reason.TIMEOUT and g.timeouts == 1


def test_no_command_means_stopped() -> None:
    g = governor()
    assert g.update(0.0, 0.02) == Twist2D.zero() and g.reason is Reason.NO_COMMAND


def test_saturation_scales_the_whole_twist() -> None:
    g = governor()  # 0.5 m/s, 0.5 m/s, 1.5 rad/s
    g.command(Twist2D(1.0, 0.5, 3.0), now=0.0)
    applied = g.update(0.0, 0.02).as_array()
    np.testing.assert_allclose(applied, [0.5, 0.25, 1.5], rtol=1e-12)


def test_acceleration_limit_scales_the_whole_change() -> None:
    g = governor(LimitsConfig(max_accel_linear_x=1.0, max_accel_linear_y=1.0))
    g.command(Twist2D(0.4, 0.2, 0.0), now=0.0)
    dt = 0.02
    speeds = [g.update(k * dt, dt).as_array() for k in range(25)]
    # x is the binding axis: +1 m/s^2 * 0.02 s per step; y follows in proportion
    np.testing.assert_allclose(speeds[0], [0.02, 0.01, 0.0], rtol=1e-12)
    np.testing.assert_allclose(speeds[9], [0.2, 0.1, 0.0], rtol=1e-9)
    np.testing.assert_allclose(speeds[19], [0.4, 0.2, 0.0], rtol=1e-9)
    np.testing.assert_allclose(speeds[24], [0.4, 0.2, 0.0], rtol=1e-9)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_commands_are_refused_and_counted(bad: float) -> None:
    g = governor()
    assert not g.command(Twist2D(bad, 0.0, 0.0), now=0.0)
    assert not g.command(Twist2D(0.1, 0.0, 0.0), now=bad)
    assert g.rejected == 2 and g.update(0.0, 0.02) == Twist2D.zero()
    g.command(Twist2D(0.1, 0.0, 0.0), now=0.0)
    assert not g.command(Twist2D(0.0, 0.0, bad), now=0.1)  # the valid command keeps running
    assert g.update(0.1, 0.02).linear_x == 0.1


def test_latest_command_wins() -> None:
    g = governor()
    g.command(Twist2D(0.1, 0.0, 0.0), now=0.0)
    g.command(Twist2D(-0.3, 0.0, 0.2), now=0.01)
    assert g.update(0.02, 0.02).as_array().tolist() == [-0.3, 0.0, 0.2]


def test_unicycle_drops_sideways_velocity_without_slowing_the_rest() -> None:
    g = governor(model=DriveModel.UNICYCLE)
    g.command(Twist2D(0.3, 5.0, 0.4), now=0.0)
    assert g.update(0.0, 0.02).as_array().tolist() == [0.3, 0.0, 0.4]

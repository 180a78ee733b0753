"""Mounting transforms and integrators."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.kinematics import DriveModel, Mounting, integrate_base, integrate_body_twist
from service.messages import Pose2D, Twist2D


def test_default_mounting_puts_mic_one_on_the_right_and_front_ahead() -> None:
    mic = Mounting().mic_pose(Pose2D(0, 0, 0))
    assert mic.theta == pytest.approx(-math.pi / 2)  # x_M points right: mic 1 on the right
    twist = Mounting().mic_to_base(np.array([0.0, 0.2, 0.0]))  # +y_M
    assert twist.linear_x == pytest.approx(0.2) and abs(twist.linear_y) < 1e-15


def test_mic_to_base_inverts_base_to_mic_with_a_lever_arm() -> None:
    mounting = Mounting(offset_x=0.15, offset_y=-0.05, yaw=-1.2)
    u = np.array([0.1, -0.07, 0.4])
    twist = mounting.mic_to_base(u)
    np.testing.assert_allclose(mounting.base_to_mic(twist), u, atol=1e-15)


def test_lever_arm_moves_the_mic_frame_as_the_base_rotates() -> None:
    mounting = Mounting(offset_x=0.3, offset_y=0.0, yaw=0.0)
    base, dt = Pose2D(1.0, 2.0, 0.3), 1e-6
    u = np.array([0.05, 0.02, 0.5])
    twist = mounting.mic_to_base(u)
    moved = integrate_base(base, twist, dt, DriveModel.HOLONOMIC)
    before, after = mounting.mic_pose(base), mounting.mic_pose(moved)
    velocity_world = (after.as_array() - before.as_array()) / dt
    c, s = math.cos(before.theta), math.sin(before.theta)
    body = np.array(
        [
            c * velocity_world[0] + s * velocity_world[1],
            -s * velocity_world[0] + c * velocity_world[1],
            velocity_world[2],
        ]
    )
    np.testing.assert_allclose(body, u, atol=1e-6)


def test_integrator_is_exact_on_an_arc() -> None:
    pose = integrate_body_twist(Pose2D(0, 0, 0), 1.0, 0.0, math.pi, 1.0)  # half circle, r = 1/pi
    assert pose.x == pytest.approx(0.0, abs=1e-12)
    assert pose.y == pytest.approx(2 / math.pi)
    assert pose.theta == pytest.approx(math.pi)


def test_unicycle_cannot_slide() -> None:
    pose = integrate_base(Pose2D(0, 0, 0), Twist2D(0.0, 1.0, 0.0), 1.0, DriveModel.UNICYCLE)
    assert pose.as_array() == pytest.approx([0, 0, 0])

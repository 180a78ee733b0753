"""Write your own base adapter: a differential drive that turns each twist into wheel speeds.

A base adapter is a plain object (``adapters.base.BaseAdapter``): ``apply(twist, now)`` takes
the newest command, ``step(dt)`` applies it for ``dt`` seconds and returns the pose.
``adapters.runner.AdapterRunner`` wires it to the bus: it subscribes to ``robot/cmd_vel``,
ticks at 50 Hz and publishes ``robot/odom``, ``robot/pose`` and ``robot/base/state``.
``adapters.governor.CommandGovernor`` gives it the command timeout (0.5 s) and the velocity
and acceleration limits every adapter shares. Replace ``send_wheel_speeds`` with your motor
driver's call.

    python examples/own_base_adapter.py --connect tcp/127.0.0.1:7447 --duration 10
"""

from __future__ import annotations

import argparse
import threading
from typing import Any

from adapters.config import GovernorConfig
from adapters.governor import CommandGovernor
from adapters.runner import AdapterRunner
from service.bus import BusConfig, SessionMode, open_session
from service.kinematics import DriveModel, integrate_base
from service.messages import Pose2D, Twist2D

WHEEL_RADIUS_M = 0.05
TRACK_WIDTH_M = 0.30  # distance between the two wheels


def send_wheel_speeds(left: float, right: float) -> None:
    """The motor driver: wheel speeds [rad/s], positive forward."""
    print(f"wheels: left {left:+6.2f} rad/s  right {right:+6.2f} rad/s", flush=True)


class DiffDriveBase:
    """A two-wheel base: (v, wz) in the base frame (REP 103) to wheel speeds; odometry by dead
    reckoning from the applied twist. ``pose`` [m, m, rad] in the odom frame, ``time`` [s]."""

    def __init__(self, print_every: int = 25) -> None:
        self.governor = CommandGovernor(GovernorConfig(), DriveModel.UNICYCLE)
        self._pose = Pose2D(0.0, 0.0, 0.0)
        self._time = 0.0
        self._steps = 0
        self._print_every = print_every

    @property
    def model(self) -> DriveModel:
        return DriveModel.UNICYCLE

    @property
    def pose(self) -> Pose2D:
        return self._pose

    @property
    def twist(self) -> Twist2D:
        return self.governor.current

    @property
    def time(self) -> float:
        return self._time

    def apply(self, twist: Twist2D, now: float) -> bool:
        return self.governor.command(twist, now)

    def step(self, dt: float) -> Pose2D:
        twist = self.governor.update(self._time, dt)  # timeout and limits applied
        v, wz = twist.linear_x, twist.angular_z
        half = wz * TRACK_WIDTH_M / 2
        if self._steps % self._print_every == 0:
            send_wheel_speeds((v - half) / WHEEL_RADIUS_M, (v + half) / WHEEL_RADIUS_M)
        self._pose = integrate_base(self._pose, twist, dt, DriveModel.UNICYCLE)
        self._time += dt
        self._steps += 1
        return self._pose

    def state(self) -> dict[str, Any]:
        return {"model": "unicycle", "time": self._time, "reason": self.governor.reason.value}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="router endpoint")
    parser.add_argument("--duration", type=float, default=10.0, help="stop after [s]")
    args = parser.parse_args()
    bus = BusConfig(mode=SessionMode.CLIENT, connect=(args.connect,))
    stop = threading.Event()
    threading.Timer(args.duration, stop.set).start()
    with open_session(bus) as session, AdapterRunner(session, bus, DiffDriveBase()) as runner:
        runner.run(stop)
    print(f"odometry: x {runner.adapter.pose.x:.3f} m, y {runner.adapter.pose.y:.3f} m")


if __name__ == "__main__":
    main()

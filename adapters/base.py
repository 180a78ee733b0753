"""The protocol every base adapter follows.

A base adapter is a plain object on one clock (seconds; the monotonic clock in real time, a
simulation clock in lockstep):

* ``apply(twist, now)``: the latest command, base frame (REP 103), received at ``now``; latest
  wins; a non-finite twist is refused and counted, never applied.
* ``step(dt)``: advance one control period of ``dt`` seconds: choose the twist to apply (command
  timeout, velocity and acceleration limits: :class:`adapters.governor.CommandGovernor`), send
  it to the motors or integrate it, and return the new pose estimate.
* ``pose``, ``twist``, ``time``: base pose in the odom/world frame [m, m, rad], twist being
  applied [m/s, m/s, rad/s], the adapter's clock [s].
* ``state()``: a JSON-able dict for ``<ns>/base/state``.

:class:`adapters.runner.AdapterRunner` wires any adapter to the bus.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from service.kinematics import DriveModel
from service.messages import Pose2D, Twist2D


@runtime_checkable
class BaseAdapter(Protocol):
    """A robot base that takes base-frame twists (see the module docstring)."""

    @property
    def model(self) -> DriveModel: ...

    @property
    def pose(self) -> Pose2D: ...

    @property
    def twist(self) -> Twist2D: ...

    @property
    def time(self) -> float: ...

    def apply(self, twist: Twist2D, now: float) -> bool: ...

    def step(self, dt: float) -> Pose2D: ...

    def state(self) -> dict[str, Any]: ...

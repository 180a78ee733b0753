"""The command governor every base adapter shares: latest command wins, command timeout,
velocity and acceleration limits, and no non-finite value ever reaches a motor.

A plain object driven by its owner's clock: ``command(twist, now)`` when a command arrives,
``update(now, dt)`` once per control period to get the twist to hold over [now, now + dt].
"""

from __future__ import annotations

import enum
import math

import numpy as np

from adapters.config import GovernorConfig
from service.kinematics import DriveModel
from service.messages import Twist2D

_CLOCK_SLACK_S = 1e-9  # sums of float periods land a hair past the timeout (50 x 0.01 s)


class Reason(enum.Enum):
    """Why the governor applies what it applies."""

    NO_COMMAND = "no_command"  # nothing received yet: stopped
    ACTIVE = "active"  # following the latest command
    TIMEOUT = "timeout"  # the latest command is older than the timeout: stopped


class CommandGovernor:
    """Turns the latest command into the twist to apply, base frame [m/s, m/s, rad/s].

    A command is valid on [t_cmd, t_cmd + timeout]: a period that would end after that applies
    zero at once (a safety stop, not rate limited), so the base never moves on a command older
    than the timeout. Otherwise the command is saturated (whole twist scaled, direction kept) and
    the change from the current twist is rate limited (whole change scaled).
    """

    def __init__(self, config: GovernorConfig, model: DriveModel) -> None:
        lim = config.limits
        self._timeout = config.command_timeout_s
        self._vmax = np.array([lim.max_linear_x, lim.max_linear_y, lim.max_angular_z])
        if model is DriveModel.UNICYCLE:
            self._vmax[1] = 0.0
        self._amax = np.array(
            [lim.max_accel_linear_x, lim.max_accel_linear_y, lim.max_accel_angular_z]
        )
        self._command: np.ndarray | None = None
        self._command_time = -math.inf
        self._current = np.zeros(3)
        self.reason = Reason.NO_COMMAND
        self.rejected = 0  # non-finite commands refused
        self.timeouts = 0  # transitions into TIMEOUT

    @property
    def command_time(self) -> float:
        """Time of the latest accepted command on the owner's clock [s]; -inf before any."""
        return self._command_time

    @property
    def current(self) -> Twist2D:
        return Twist2D(*(float(v) for v in self._current))

    def command(self, twist: Twist2D, now: float) -> bool:
        """Take ``twist`` received at ``now`` [s]; refuses (and counts) a non-finite one."""
        if not (twist.is_finite() and math.isfinite(now)):
            self.rejected += 1
            return False
        self._command = twist.as_array()
        self._command_time = now
        return True

    def _saturate(self, v: np.ndarray) -> np.ndarray:
        v = np.where(self._vmax > 0, v, 0.0)
        over = np.abs(v) / np.where(self._vmax > 0, self._vmax, np.inf)
        worst = float(over.max())
        return v / worst if worst > 1.0 else v

    def _rate_limit(self, target: np.ndarray, dt: float) -> np.ndarray:
        delta = target - self._current
        worst = float((np.abs(delta) / (self._amax * dt)).max()) if dt > 0 else 0.0
        return self._current + (delta / worst if worst > 1.0 else delta)

    def update(self, now: float, dt: float) -> Twist2D:
        """The twist to hold over [now, now + dt] (dt [s] >= 0)."""
        if self._command is None:
            self.reason = Reason.NO_COMMAND
            self._current = np.zeros(3)
        elif now + dt - self._command_time > self._timeout + _CLOCK_SLACK_S:
            if self.reason is not Reason.TIMEOUT:
                self.timeouts += 1
            self.reason = Reason.TIMEOUT
            self._current = np.zeros(3)
        else:
            self.reason = Reason.ACTIVE
            self._current = self._rate_limit(self._saturate(self._command), dt)
        return self.current

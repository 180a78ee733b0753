"""Configuration of base adapters: command governor (timeout, limits), runner, simulated base."""

from __future__ import annotations

import enum
import re

from pydantic import BaseModel, ConfigDict, Field, field_validator

from service.kinematics import DriveModel


class LimitsConfig(BaseModel):
    """Velocity and acceleration limits of a base, per axis of the base frame (REP 103).

    A velocity limit of 0 disables the axis. Saturation scales the whole twist (the direction
    of motion is kept); acceleration limiting scales the whole velocity change.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_linear_x: float = Field(0.5, ge=0, description="|v_x| limit [m/s]")
    max_linear_y: float = Field(0.5, ge=0, description="|v_y| limit [m/s] (unicycle: ignored)")
    max_angular_z: float = Field(1.5, ge=0, description="|w_z| limit [rad/s]")
    max_accel_linear_x: float = Field(1.0, gt=0, description="|dv_x/dt| limit [m/s^2]")
    max_accel_linear_y: float = Field(1.0, gt=0, description="|dv_y/dt| limit [m/s^2]")
    max_accel_angular_z: float = Field(3.0, gt=0, description="|dw_z/dt| limit [rad/s^2]")


class GovernorConfig(BaseModel):
    """What a base does with the commands it receives."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    command_timeout_s: float = Field(
        0.5,
        gt=0,
        description="stop when no valid command arrived for this long [s] (diff_drive_controller "
        "cmd_vel_timeout and twist_mux use 0.5 s); the stop is immediate, not rate limited",
    )
    limits: LimitsConfig = Field(default_factory=LimitsConfig, description="velocity limits")


class SimBaseConfig(BaseModel):
    """The simulated kinematic base."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    model: DriveModel = Field(
        DriveModel.HOLONOMIC,
        description="holonomic (vx, vy, wz) or unicycle (v, wz; linear_y ignored). Unitless.",
    )
    governor: GovernorConfig = Field(
        default_factory=GovernorConfig, description="timeout and limits"
    )


class ClockMode(enum.Enum):
    """How the runner advances its adapter."""

    REALTIME = "realtime"  # run() at a fixed rate on time.monotonic
    LOCKSTEP = "lockstep"  # the caller drives tick(dt) with a simulation clock


class RunnerConfig(BaseModel):
    """The loop that wires a base adapter to the bus."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field("sim_base", description="adapter name, last chunk of its liveliness key")
    rate_hz: float = Field(50.0, gt=0, le=1000, description="apply/publish rate [Hz]")
    clock: ClockMode = Field(ClockMode.REALTIME, description="real time or lockstep. Unitless.")

    @field_validator("name")
    @classmethod
    def _check_name(cls, value: str) -> str:
        if not re.fullmatch(r"[A-Za-z0-9_\-.]+", value):
            raise ValueError(f"adapter name must be one key chunk [A-Za-z0-9_-.]: {value!r}")
        return value

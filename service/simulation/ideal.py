"""The ideal closed loop: features from geometry (no acoustics), the control law, and an exact
kinematic integrator. It checks the control core alone: ideal homing of Fig. 3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from service.control.config import ControlConfig
from service.control.interaction import InteractionStrategy
from service.control.law import DofSelection, ServoLaw
from service.geometry import FieldModel, MicPair, directions_and_distances, ideal_tau
from service.kinematics import DriveModel, Mounting, integrate_base, wrap_angle
from service.messages import FloatArray, Pose2D
from service.scene import DEFAULT_SCENE, SceneConfig


@dataclass(frozen=True)
class IdealLoopSettings:
    """Settings of one ideal run: step dt [s] (the hop period of 512 samples at 16 kHz),
    time limit [s], convergence tolerances on the mic-frame pose [m], [deg]."""

    dt: float = 0.032
    max_time: float = 120.0
    position_tolerance: float = 1e-3
    heading_tolerance_deg: float = 0.1
    field_model: FieldModel = FieldModel.FAR
    base_model: DriveModel = DriveModel.HOLONOMIC
    mounting: Mounting = field(default_factory=Mounting)
    spacing: float = 0.2


@dataclass(frozen=True)
class IdealRun:
    """Result: times (T,) [s], mic-frame poses (T, 3) [m, m, rad], errors (T, n) [s],
    mic-frame commands (T, 3)."""

    strategy: InteractionStrategy
    times: FloatArray
    poses: FloatArray
    errors: FloatArray
    commands: FloatArray
    converged: bool
    final_position_error_m: float
    final_heading_error_deg: float

    @property
    def steps(self) -> int:
        return int(self.times.size - 1)

    def summary(self) -> dict[str, object]:
        return {
            "converged": self.converged,
            "final_position_error_m": self.final_position_error_m,
            "final_heading_error_deg": self.final_heading_error_deg,
            "steps": self.steps,
            "sim_time_s": float(self.times[-1]),
            "strategy": self.strategy.value,
            "final_error_norm_s": float(np.linalg.norm(self.errors[-1])),
        }


def pose_errors(mic: Pose2D, home: Pose2D) -> tuple[float, float]:
    """Position error [m] and absolute heading error [deg] of a mic-frame pose."""
    return (
        math.hypot(mic.x - home.x, mic.y - home.y),
        abs(math.degrees(wrap_angle(mic.theta - home.theta))),
    )


def run_ideal_homing(
    control: ControlConfig,
    scene: SceneConfig = DEFAULT_SCENE,
    settings: IdealLoopSettings | None = None,
) -> IdealRun:
    """Drive the mic frame from scene.start to scene.home with ideal TDOA features.

    The law uses the true distances where its strategy needs them and ell* at the home.
    """
    cfg = settings or IdealLoopSettings()
    mics = MicPair(cfg.spacing)
    sources = scene.source_array()
    home = scene.home.to_pose()
    tau_star = ideal_tau(home, sources, mics, cfg.field_model)
    _, ell_star = directions_and_distances(home, sources)
    dof = DofSelection.for_base(cfg.base_model, cfg.mounting)
    law = ServoLaw.for_home(control, tau_star, mics.max_tau, ell_star, dof)
    base = cfg.mounting.base_pose(scene.start.to_pose())
    times, poses, errors, commands = [], [], [], []
    n_steps = math.ceil(cfg.max_time / cfg.dt)
    converged = False
    for step in range(n_steps + 1):
        mic = cfg.mounting.mic_pose(base)
        _, ell = directions_and_distances(mic, sources)
        hop = law.step(ideal_tau(mic, sources, mics, cfg.field_model), ell)
        command = hop.command
        times.append(step * cfg.dt)
        poses.append(mic.as_array())
        errors.append(command.error)
        commands.append(command.u)
        position_error, heading_error = pose_errors(mic, home)
        if position_error <= cfg.position_tolerance and heading_error <= cfg.heading_tolerance_deg:
            converged = True
            break
        base = integrate_base(base, hop.twist, cfg.dt, cfg.base_model)
    return IdealRun(
        strategy=control.strategy,
        times=np.array(times),
        poses=np.array(poses),
        errors=np.array(errors),
        commands=np.array(commands),
        converged=converged,
        final_position_error_m=position_error,
        final_heading_error_deg=heading_error,
    )

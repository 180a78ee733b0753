"""The control law u = -lambda J_hat^+ e (eq. 5), with the diagnostics of its pseudo-inverse.

The SVD is taken on the normalised task J_hat / A and e / A (differences of cosines), so that
singular values, condition numbers and the damping threshold do not depend on the microphone
spacing; the command is the same as with J_hat and e in seconds. The arithmetic of a hop is
one call of ``compiled.law_hop``; this module packs a task's constants for it, checks a
hop's shapes and turns a refusal into an error that says what is wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from service.control import compiled
from service.control.config import ControlConfig
from service.control.features import TdoaFeatures, tau_refusal
from service.control.interaction import InteractionModel
from service.control.small_svd import svd_pseudo_inverse
from service.errors import AuralServoError, ControlError, GeometryError
from service.kinematics import DriveModel, Mounting
from service.messages import ControlDiagnostics, FloatArray, Twist2D, VelocityCommand


@dataclass(frozen=True)
class PseudoInverse:
    """J^+ (m, k) of a task J (k, m) and what it took: rank, singular values, condition number,
    and whether damped least squares replaced the plain pseudo-inverse."""

    matrix: FloatArray
    rank: int
    singular_values: FloatArray
    condition_number: float
    damped: bool


def pseudo_inverse(
    task: npt.ArrayLike, rank_tolerance: float = 1e-6, damping_threshold: float = 0.0
) -> PseudoInverse:
    """Moore-Penrose pseudo-inverse of a finite task (k, m) through the SVD; damped least
    squares with factor mu = damping_threshold when the smallest singular value falls below it
    (``small_svd.svd_pseudo_inverse``, the law's own)."""
    matrix = np.array(task, dtype=np.float64, order="C", ndmin=2)  # writable: one type
    if matrix.ndim != 2 or matrix.size == 0 or not np.isfinite(matrix).all():
        raise ControlError(f"a task must be a finite, non-empty matrix, got {matrix.tolist()}")
    inverse, s, rank, damped, condition = svd_pseudo_inverse(
        matrix, float(rank_tolerance), float(damping_threshold)
    )
    if s[0] <= 0.0:
        raise ControlError("the interaction matrix is zero: no feature carries information")
    return PseudoInverse(inverse, rank, s, condition, damped)


@dataclass(frozen=True)
class DofSelection:
    """Which DOF the base can move: u_mic = matrix @ q, q (m,); ``angular`` (m,) flags the
    coordinates of q that are angular rates (the others are linear speeds); the mounting and
    the drive turn u into the base-frame twist."""

    matrix: FloatArray
    angular: tuple[bool, ...]
    mounting: Mounting = field(default_factory=Mounting)
    model: DriveModel = DriveModel.HOLONOMIC

    @classmethod
    def for_base(cls, model: DriveModel, mounting: Mounting | None = None) -> DofSelection:
        """Holonomic: q = u (vx, vy, wz) in the mic frame. Unicycle: q = (v, wz) of the base,
        through the columns of J_hat that the base can drive (mounting and lever arm included)."""
        mounting = mounting or Mounting()
        if model is DriveModel.HOLONOMIC:
            return cls(np.eye(3), (False, False, True), mounting, model)
        return cls(mounting.base_to_mic_matrix(model), (False, True), mounting, model)


class LawStep(NamedTuple):
    """One hop of the law: the command (mic frame), the base-frame twist that executes it
    (linear_y 0 on a unicycle) and the motion prior tau_rate = J_tau u (n,) [s/s]."""

    command: VelocityCommand
    twist: Twist2D
    tau_rate: FloatArray


class ServoLaw:
    """u = -lambda J_hat^+ e for a taught home (desired TDOAs) and one interaction strategy."""

    def __init__(self, config: ControlConfig, interaction: InteractionModel,
                 dof: DofSelection | None = None) -> None:
        self.config = config
        self.interaction = interaction
        self.dof = dof = dof or DofSelection.for_base(DriveModel.HOLONOMIC)
        desired = interaction.desired
        self.n = desired.n
        limits = [config.max_angular_speed if a else config.max_linear_speed for a in dof.angular]
        kind, value, at_infinity, slope = config.gain_parameters
        mounting = dof.mounting
        self._task = compiled.pack_task(
            desired.tau, interaction.desired_distance, interaction.desired_matrix, limits,
            dof.matrix, max_tau=desired.max_tau,
            tau_limit=desired.max_tau * (1.0 + config.tau_tolerance),
            rank_tolerance=config.rank_tolerance, damping=config.damping_threshold,
            gain_kind=kind, gain_value=value, gain_at_infinity=at_infinity, gain_slope=slope,
            strategy=interaction.strategy.code, unicycle=dof.model is DriveModel.UNICYCLE,
            cos_yaw=math.cos(mounting.yaw), sin_yaw=math.sin(mounting.yaw),
            offset_x=mounting.offset_x, offset_y=mounting.offset_y, n_dof=dof.matrix.shape[1],
        )
        # a hop at home: compiled (or loaded) here, not at the first hop of a real-time loop
        hop = np.concatenate((desired.tau, np.ones(self.n), interaction.desired_distance))
        compiled.law_hop(hop, self._task, np.empty(compiled.output_size(self.n)))

    @classmethod
    def for_home(cls, config: ControlConfig, tau_star: npt.ArrayLike, max_tau: float,
                 desired_distance: npt.ArrayLike | None = None,
                 dof: DofSelection | None = None) -> ServoLaw:
        """Law for desired TDOAs tau* (n,) [s]; ell* defaults to config.desired_distance_m."""
        desired = TdoaFeatures.measured(tau_star, max_tau, config.tau_tolerance)
        distance = config.desired_distance_m if desired_distance is None else desired_distance
        model = InteractionModel(config.strategy, desired, distance)
        return cls(config, model, dof)

    @property
    def max_tau(self) -> float:
        return self.interaction.desired.max_tau

    def compute(self, tau: npt.ArrayLike, distance: npt.ArrayLike | None = None,
                weights: npt.ArrayLike | None = None, stamp: float = 0.0) -> VelocityCommand:
        """Command for measured tau (n,) [s]; ``distance`` (n,) [m] for the strategies that need
        it; ``weights`` (n,) in [0, 1] (tracker confidences) give a weighted pseudo-inverse."""
        return self.step(tau, distance, weights, stamp).command

    def step(self, tau: npt.ArrayLike, distance: npt.ArrayLike | None = None,
             weights: npt.ArrayLike | None = None, stamp: float = 0.0) -> LawStep:
        """``compute``, with the twist and the motion prior of the hop (``LawStep``). A feature
        of weight 0 is no part of the task; its tau, clamped to [-A, A], only gives its motion
        prior. Raises an AuralServoError that says what is wrong instead of a command that
        is not finite."""
        n = self.n
        hop = self._hop(tau, distance, weights)
        out = np.empty(compiled.output_size(n))
        status, rank, n_singular, damped, condition, saturated, gain, error_norm = (
            compiled.law_hop(hop, self._task, out)
        )
        if status != compiled.OK:
            raise self._refusal(status, hop)
        singular = tuple(out[6 + 2 * n:6 + 2 * n + n_singular].tolist())
        diagnostics = ControlDiagnostics(rank, singular, condition, damped, saturated,
                                         error_norm, gain)
        command = VelocityCommand(out[:3], out[3:3 + n], diagnostics, stamp)
        linear_x, linear_y, angular_z = out[3 + 2 * n:6 + 2 * n].tolist()
        return LawStep(command, Twist2D(linear_x, linear_y, angular_z, stamp),
                       out[3 + n:3 + 2 * n])

    def _hop(
        self, tau: npt.ArrayLike, distance: npt.ArrayLike | None, weights: npt.ArrayLike | None
    ) -> FloatArray:
        """(tau, weights, ell) (3n,) as ``compiled.law_hop`` takes them."""
        n = self.n
        if distance is None:
            strategy = self.interaction.strategy
            if strategy.needs_current_distance:
                raise ControlError(f"strategy '{strategy.value}' needs the current distances ell")
            distance = self.interaction.desired_distance
        hop = np.empty(3 * n)
        for name, values, start in (("tau", tau, 0), ("weights", weights, n),
                                    ("ell", distance, 2 * n)):
            try:
                if values is None:  # no weights: every feature counts fully
                    values = 1.0
                elif name != "ell" and len(values) != n:  # type: ignore[arg-type]
                    raise ValueError
                hop[start:start + n] = values  # one ell may stand for all
            except (TypeError, ValueError):
                raise GeometryError(f"{n} features: {name} must be {n} numbers, got "
                                    f"{np.asarray(values).tolist()}") from None
        return hop

    def _refusal(self, status: int, hop: FloatArray) -> AuralServoError:
        """The error for a hop that ``compiled.law_hop`` refused with ``status``."""
        n = self.n
        if status in (compiled.TAU_NOT_FINITE, compiled.TAU_BEYOND_END_FIRE):
            return tau_refusal(status, hop[:n], self.max_tau)
        return {
            compiled.BAD_WEIGHTS: ControlError(
                f"weights must be {n} finite values in [0, 1], got {hop[n:2 * n].tolist()}"),
            compiled.NO_WEIGHT: ControlError("every feature has weight 0: nothing to servo on"),
            compiled.BAD_DISTANCE: GeometryError(
                f"distances ell must be finite and > 0 [m], got {hop[2 * n:].tolist()}"),
            compiled.ZERO_TASK: ControlError(
                "the interaction matrix is zero: no feature carries information"),
        }.get(status, ControlError("the control law produced a non-finite command"))

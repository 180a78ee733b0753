"""The control law u = -lambda J_hat^+ e (eq. 5), with the diagnostics of its pseudo-inverse.

The SVD is taken on the normalised task J_hat / A and e / A (differences of cosines), so that
singular values, condition numbers and the damping threshold do not depend on the microphone
spacing; the command is the same as with J_hat and e in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from service.control.compiled import (
    NON_FINITE,
    ZERO_TASK,
    condition_number,
    saturated,
    svd_pseudo_inverse,
    warm_up,
    weighted_command,
)
from service.control.config import ControlConfig
from service.control.features import TdoaFeatures
from service.control.interaction import InteractionModel
from service.errors import ControlError
from service.kinematics import DriveModel, Mounting
from service.messages import ControlDiagnostics, FloatArray, VelocityCommand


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
    task: FloatArray, rank_tolerance: float = 1e-6, damping_threshold: float = 0.0
) -> PseudoInverse:
    """Moore-Penrose pseudo-inverse of a finite task (k, m) through the SVD; damped least
    squares with factor mu = damping_threshold when the smallest singular value falls below it
    (``compiled.svd_pseudo_inverse``)."""
    # a writable float64 copy and float scalars: any other types would make numba compile
    # another version of the kernel (~2 s) inside the loop
    matrix, s, rank, damped = svd_pseudo_inverse(
        np.array(task, dtype=np.float64, order="C"), float(rank_tolerance),
        float(damping_threshold),
    )
    if s.size == 0 or s[0] <= 0.0:
        raise ControlError("the interaction matrix is zero: no feature carries information")
    return PseudoInverse(matrix, int(rank), s, condition_number(s), bool(damped))


@dataclass(frozen=True)
class DofSelection:
    """Which DOF the base can move: u_mic = matrix @ q, q (m,); ``angular`` (m,) flags the
    coordinates of q that are angular rates (the others are linear speeds)."""

    matrix: FloatArray
    angular: tuple[bool, ...]

    @classmethod
    def for_base(cls, model: DriveModel, mounting: Mounting | None = None) -> DofSelection:
        """Holonomic: q = u (vx, vy, wz) in the mic frame. Unicycle: q = (v, wz) of the base,
        through the columns of J_hat that the base can drive (mounting and lever arm included)."""
        if model is DriveModel.HOLONOMIC:
            return cls(np.eye(3), (False, False, True))
        return cls((mounting or Mounting()).base_to_mic_matrix(model), (False, True))


def saturate(q: FloatArray, limits: FloatArray) -> tuple[FloatArray, bool]:
    """Scale the whole command so that every |q_i| <= limits_i; keeps its direction."""
    return saturated(np.array(q, dtype=np.float64), np.array(limits, dtype=np.float64))


class ServoLaw:
    """u = -lambda J_hat^+ e for a taught home (desired TDOAs) and one interaction strategy."""

    def __init__(
        self,
        config: ControlConfig,
        interaction: InteractionModel,
        dof: DofSelection | None = None,
    ) -> None:
        self.config = config
        self.interaction = interaction
        self.dof = dof or DofSelection.for_base(DriveModel.HOLONOMIC)
        self._gain = config.make_gain()
        self._limits = np.array(
            [config.max_angular_speed if a else config.max_linear_speed for a in self.dof.angular]
        )
        self._all_dof = bool(np.array_equal(self.dof.matrix, np.eye(3)))  # q = u: no products
        # the kernel's arguments in the types it was compiled for (any other would make numba
        # compile another version of it, ~2 s, inside the loop)
        self._dof_matrix = np.array(self.dof.matrix, dtype=np.float64, order="C")
        self._rank_tolerance = float(config.rank_tolerance)
        self._damping = float(config.damping_threshold)
        self._gain_parameters = self._gain.parameters
        warm_up()  # compiled (or loaded) here, not at the first hop of a real-time loop

    @classmethod
    def for_home(
        cls,
        config: ControlConfig,
        tau_star: npt.ArrayLike,
        max_tau: float,
        desired_distance: npt.ArrayLike | None = None,
        dof: DofSelection | None = None,
    ) -> ServoLaw:
        """Law for desired TDOAs tau* (n,) [s]; ell* defaults to config.desired_distance_m."""
        desired = TdoaFeatures.measured(tau_star, max_tau, config.tau_tolerance)
        distance = config.desired_distance_m if desired_distance is None else desired_distance
        model = InteractionModel(config.strategy, desired, distance)
        return cls(config, model, dof)

    def kernel_constants(
        self,
    ) -> tuple[FloatArray, bool, float, float, tuple[int, float, float, float], FloatArray]:
        """(G (3, m), all DOF, rank tolerance, damping, gain, limits (m,)) in the types
        ``compiled.weighted_command`` was compiled for (``compiled.servo_step``'s ``law``)."""
        return (self._dof_matrix, self._all_dof, self._rank_tolerance, self._damping,
                self._gain_parameters, self._limits)

    @property
    def max_tau(self) -> float:
        return self.interaction.desired.max_tau

    def compute(
        self,
        tau: npt.ArrayLike,
        distance: npt.ArrayLike | None = None,
        weights: npt.ArrayLike | None = None,
        stamp: float = 0.0,
    ) -> VelocityCommand:
        """Command for measured tau (n,) [s]; ``distance`` (n,) [m] for the strategies that need
        it; ``weights`` (n,) in [0, 1] (tracker confidences) give a weighted pseudo-inverse."""
        return self.compute_features(self.features(tau), distance, weights, stamp)

    def features(self, tau: npt.ArrayLike) -> TdoaFeatures:
        """Measured tau (n,) [s] as features, with this law's end-fire tolerance."""
        return TdoaFeatures.measured(tau, self.max_tau, self.config.tau_tolerance)

    def compute_features(
        self,
        features: TdoaFeatures,
        distance: npt.ArrayLike | None = None,
        weights: npt.ArrayLike | None = None,
        stamp: float = 0.0,
    ) -> VelocityCommand:
        """``compute`` for features already built (the servo stage reuses them).

        The task is J_hat / A and e / A, each row times the square root of its weight; a
        feature of weight 0 is not part of the task: its zero row would only add a zero
        singular value (rank and condition of a task it does not belong to), and its error
        must not set the gain (``compiled.weighted_command``, one compiled call).
        """
        error = features.error(self.interaction.desired)
        jhat = self.interaction.matrix(features, distance)
        u, s, rank, damped, condition, saturated, gain, error_norm, status = weighted_command(
            jhat, error, 1.0 / self.max_tau, self._dof_matrix, self._all_dof,
            self._weights(weights, features.n), weights is not None, self._rank_tolerance,
            self._damping, self._gain_parameters, self._limits,
        )
        if status == ZERO_TASK:
            raise ControlError("the interaction matrix is zero: no feature carries information")
        if status == NON_FINITE:
            raise ControlError("the control law produced a non-finite command")
        diagnostics = ControlDiagnostics(
            rank=rank,
            singular_values=tuple(s.tolist()),
            condition_number=condition,
            damped=damped,
            saturated=saturated,
            error_norm=error_norm,
            gain=gain,
        )
        return VelocityCommand(u=u, error=error, diagnostics=diagnostics, stamp=stamp)

    @staticmethod
    def _weights(weights: npt.ArrayLike | None, n: int) -> FloatArray:
        if weights is None:
            return np.ones(n)
        w = np.array(weights, dtype=float, ndmin=1)  # a writable copy: one kernel type
        values = w.tolist()
        if w.shape != (n,) or not all(math.isfinite(v) and 0 <= v <= 1 for v in values):
            raise ControlError(f"weights must be {n} finite values in [0, 1], got {w.tolist()}")
        if not any(v > 0 for v in values):
            raise ControlError("every feature has weight 0: nothing to servo on")
        return w

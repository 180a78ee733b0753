"""The approximations of the interaction matrix of Section IV-C, as an explicit enum.

``InteractionModel`` computes the estimate J_hat (n, 3) of J_tau used by the control law. The
distances ell come from the caller: the true ones in simulation, an estimate otherwise.
"""

from __future__ import annotations

import enum

import numpy as np
import numpy.typing as npt

from service.control.features import TdoaFeatures, _distances
from service.errors import ControlError
from service.messages import FloatArray


class InteractionStrategy(enum.Enum):
    """Which J_hat the control law inverts (ViSP's setInteractionMatrixType)."""

    CURRENT = "current"  # L(s, ell): current features and current distances
    DESIRED_DISTANCE = "desired-distance"  # L(s, ell*): current features, distances at home
    DESIRED = "desired"  # L(s*, ell*): constant, computed once
    MEAN = "mean"  # (L(s, ell) + L(s*, ell*)) / 2

    @property
    def needs_current_distance(self) -> bool:
        return self in (InteractionStrategy.CURRENT, InteractionStrategy.MEAN)


class InteractionModel:
    """J_hat for one task: desired features s* (tau*) and desired distances ell* [m].

    The constant L(s*, ell*) is computed once here, at construction.
    """

    def __init__(
        self,
        strategy: InteractionStrategy,
        desired: TdoaFeatures,
        desired_distance: npt.ArrayLike,
    ) -> None:
        self.strategy = strategy
        self.desired = desired
        self.desired_distance = _distances(desired_distance, desired.n)
        self._desired_matrix = desired.interaction(self.desired_distance)
        self._desired_matrix.setflags(write=False)

    @property
    def desired_matrix(self) -> FloatArray:
        """L(s*, ell*) (n, 3), read-only."""
        return self._desired_matrix

    def matrix(self, current: TdoaFeatures, distance: npt.ArrayLike | None = None) -> FloatArray:
        """J_hat (n, 3) for the current features; ``distance`` (n,) [m] is required by the
        CURRENT and MEAN strategies and ignored by the others."""
        if current.n != self.desired.n:
            raise ControlError(f"{current.n} features measured, {self.desired.n} expected")
        strategy = self.strategy
        if strategy is InteractionStrategy.DESIRED:
            return self._desired_matrix.copy()
        if strategy is InteractionStrategy.DESIRED_DISTANCE:
            return current.interaction(self.desired_distance)
        if distance is None:
            raise ControlError(f"strategy '{strategy.value}' needs the current distances ell")
        current_matrix = current.interaction(distance)
        if strategy is InteractionStrategy.CURRENT:
            return current_matrix
        return 0.5 * (current_matrix + self._desired_matrix)


def predicted_tau_rate(
    features: TdoaFeatures, distance: npt.ArrayLike, u: npt.ArrayLike
) -> FloatArray:
    """tau_dot = J_tau u (n,) [s/s] for a mic-frame velocity u (3,): the motion prior that the
    control loop hands to the TDOA tracker."""
    velocity = np.asarray(u, dtype=float).reshape(3)
    return features.interaction(distance) @ velocity

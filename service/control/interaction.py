"""The approximations of the interaction matrix of Section IV-C, as an explicit enum.

``InteractionModel`` holds what the estimate J_hat (n, 3) of J_tau needs besides the current
features: the strategy, s*, ell* and L(s*, ell*); the control law computes J_hat per hop
(``compiled.interaction_matrix``) at distances ell from the caller: the true ones in
simulation, an estimate otherwise.
"""

from __future__ import annotations

import enum

import numpy.typing as npt

from service.control.features import TdoaFeatures, checked_distances


class InteractionStrategy(enum.Enum):
    """Which J_hat the control law inverts (ViSP's setInteractionMatrixType)."""

    CURRENT = "current"  # L(s, ell): current features and current distances
    DESIRED_DISTANCE = "desired-distance"  # L(s, ell*): current features, distances at home
    DESIRED = "desired"  # L(s*, ell*): constant, computed once
    MEAN = "mean"  # (L(s, ell) + L(s*, ell*)) / 2

    @property
    def needs_current_distance(self) -> bool:
        return self in (InteractionStrategy.CURRENT, InteractionStrategy.MEAN)

    @property
    def code(self) -> int:
        """The strategy as ``compiled`` takes it (``compiled.CURRENT`` ...)."""
        return list(InteractionStrategy).index(self)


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
        self.desired_distance = checked_distances(desired_distance, desired.n)
        self.desired_matrix = desired.interaction(self.desired_distance)
        """L(s*, ell*) (n, 3)."""

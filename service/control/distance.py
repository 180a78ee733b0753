"""Online estimate of each source's distance ell from the robot's own motion.

From eq. 10, alpha_dot + wz = (sin(alpha) vx - cos(alpha) vy) / ell: the bearing rate that the
translation causes is proportional to rho = 1 / ell. Each source keeps a scalar recursive
least-squares estimate of rho with a forgetting factor, started at the prior ell* with a small
weight; while the robot only rotates (no translation across the bearing) there is nothing to
learn and the estimate stays put. alpha_dot comes from successive TDOAs through
alpha = arccos(tau / A), smoothed over a few hops because one-hop differences are noisy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from service.control.features import TdoaFeatures
from service.errors import ControlError
from service.messages import FloatArray


@dataclass(frozen=True)
class DistanceEstimatorConfig:
    """prior_m: ell* [m]; forgetting in (0, 1] per update; prior_weight: confidence of the
    prior in units of (m/s)^2 of excitation; clamp range [m]; rate_smoothing in (0, 1]: weight
    of the newest bearing-rate sample."""

    prior_m: float = 1.5
    forgetting: float = 0.98
    prior_weight: float = 1e-3
    min_m: float = 0.3
    max_m: float = 10.0
    rate_smoothing: float = 0.3


class DistanceEstimator:
    """ell_hat (n,) [m] from TDOA features and the commanded mic-frame velocity u = (vx, vy, wz)."""

    def __init__(self, n_sources: int, config: DistanceEstimatorConfig | None = None) -> None:
        self.config = config or DistanceEstimatorConfig()
        if n_sources < 1:
            raise ControlError("the distance estimator needs at least one source")
        self._rho = np.full(n_sources, 1.0 / self.config.prior_m)
        self._weight = np.full(n_sources, self.config.prior_weight)
        self._last_alpha: FloatArray | None = None
        self._rate = np.zeros(n_sources)
        self._streak = np.zeros(n_sources, dtype=int)  # trusted hops in a row, up to the last

    @property
    def distances(self) -> FloatArray:
        """Current estimates ell_hat (n,) [m], clamped to [min_m, max_m]."""
        cfg = self.config
        rho = np.clip(self._rho, 1.0 / cfg.max_m, 1.0 / cfg.min_m)
        return 1.0 / rho

    def update(
        self,
        features: TdoaFeatures,
        u: npt.ArrayLike,
        dt: float,
        trusted: npt.ArrayLike | None = None,
    ) -> FloatArray:
        """One step of dt [s] during which the mic frame moved with u (3,); returns ell_hat.

        ``trusted`` (n,) bool: sources whose tau was measured this hop (default all). A source
        learns only from the bearing change between two trusted hops in a row: a coasting
        track follows the motion prior, which the estimate itself made (learning from it
        confirms itself), and the change across a gap holds the re-acquisition's jump. After a
        gap its smoothed rate restarts from the first clean difference."""
        alpha = features.alpha
        velocity = np.asarray(u, dtype=float).reshape(3)
        ok = np.ones(alpha.size, dtype=bool) if trusted is None else np.asarray(trusted, bool)
        if self._last_alpha is None or dt <= 0:
            self._last_alpha = alpha
            self._streak = np.where(ok, 1, 0)
            return self.distances
        raw_rate = (alpha - self._last_alpha) / dt
        self._last_alpha = alpha
        clean = ok & (self._streak >= 1)
        k = self.config.rate_smoothing
        smoothed = (1 - k) * self._rate + k * raw_rate
        self._rate = np.where(clean & (self._streak == 1), raw_rate,
                              np.where(clean, smoothed, self._rate))
        self._streak = np.where(ok, self._streak + 1, 0)
        excitation = np.sin(alpha) * velocity[0] - np.cos(alpha) * velocity[1]
        observed = self._rate + velocity[2]
        usable = clean & ~features.degenerate
        lam = self.config.forgetting
        self._weight = lam * self._weight + np.where(usable, excitation**2, 0.0)
        gain = np.where(usable, excitation / self._weight, 0.0)
        self._rho = self._rho + gain * (observed - excitation * self._rho)
        return self.distances

    def interrupt(self) -> None:
        """A hop without usable features: the next bearing change spans it, not a rate."""
        self._streak[:] = 0

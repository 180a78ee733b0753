"""TDOA features and their interaction matrices (Section II of the paper).

A feature owns its value and its interaction-matrix row (ViSP's vpBasicFeature in spirit);
its error e = tau - tau* is the law's. N sources are stacked into one ``TdoaFeatures``. The maths
is ``compiled``'s, the one the control law runs per hop; this module checks shapes and values
and says what is wrong.

Conventions (Fig. 1): tau = A cos(alpha) [s] (eq. 1), A = d / c; alpha [rad] in [0, pi] (the
sources lie in the front half plane y_M > 0 of the mic frame); u = (vx, vy, wz) is the velocity
of the mic frame expressed in the mic frame; ell [m] is the distance from the mic mid-point to
the source.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from service.control import compiled
from service.errors import GeometryError
from service.messages import FloatArray


def _vector(values: npt.ArrayLike, name: str) -> FloatArray:
    """values as a writable float64 vector (n,), n > 0."""
    arr = np.array(values, dtype=np.float64, ndmin=1)
    if arr.ndim != 1 or arr.size == 0:
        raise GeometryError(f"{name} must be a non-empty 1-D sequence, got shape {arr.shape}")
    return arr


def _finite_vector(values: npt.ArrayLike, name: str) -> FloatArray:
    """values as a writable float64 vector (n,), n > 0, every value finite."""
    arr = _vector(values, name)
    if not np.isfinite(arr).all():
        raise GeometryError(f"{name} contains NaN or Inf: {arr.tolist()}")
    return arr


def check_max_tau(max_tau: float) -> None:
    """GeometryError unless A = d / c [s] is positive and finite."""
    if not (np.isfinite(max_tau) and max_tau > 0):
        raise GeometryError(f"A = d / c must be positive and finite, got {max_tau!r}")


def checked_distances(ell: npt.ArrayLike, n: int) -> FloatArray:
    """Distances ell (n,) [m], each finite and > 0; one value stands for all n."""
    arr = _finite_vector(ell, "ell")
    if arr.size == 1 and n > 1:
        arr = np.full(n, arr[0])
    if arr.size != n:
        raise GeometryError(f"{n} features but {arr.size} distances")
    if not (arr > 0).all():
        raise GeometryError(f"distances ell must be > 0 [m], got {arr.tolist()}")
    return arr


def tau_refusal(status: int, tau: FloatArray, max_tau: float) -> GeometryError:
    """The error for measured tau (n,) [s] that ``compiled.clamp_taus`` refused with
    ``status``."""
    if status == compiled.TAU_NOT_FINITE:
        return GeometryError(f"tau contains NaN or Inf: {tau.tolist()}")
    return GeometryError(f"|tau| exceeds A = {max_tau * 1e6:.1f} us (d / c) for tau [us] = "
                         f"{np.round(tau * 1e6, 1).tolist()}")


def clamp_tau(
    tau: npt.ArrayLike, max_tau: float, tolerance: float = 0.0,
    trusted: npt.ArrayLike | None = None,
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Clamp measured TDOAs to [-A, A] and flag end-fire (degenerate) features.

    tau : (n,) [s]. Values with A < |tau| <= A (1 + tolerance) are clamped (a measurement a little
    beyond end-fire); beyond that they are physically impossible for this spacing and raise
    GeometryError, except those of an untrusted track (``trusted`` (n,) bool, default all):
    a coasting track may drift to A + the tracker's search margin. Returns (clamped tau (n,)
    [s], degenerate (n,) bool): a feature is degenerate when |tau| >= A, where sin(alpha) = 0
    and its interaction row vanishes.
    """
    check_max_tau(max_tau)
    arr = _vector(tau, "tau")
    weights = np.ones(arr.size) if trusted is None else np.array(trusted, dtype=np.float64)
    clamped = np.empty(arr.size)
    limit = float(max_tau) * (1.0 + tolerance)
    status = compiled.clamp_taus(arr, weights, float(max_tau), limit, clamped)
    if status != compiled.OK:
        raise tau_refusal(status, arr, max_tau)
    return clamped, np.abs(clamped) >= max_tau  # |clamped| >= A exactly when |tau| >= A


def alpha_to_tau(alpha: npt.ArrayLike, max_tau: float) -> FloatArray:
    """tau = A cos(alpha) (eq. 1): (n,) [s] from alpha (n,) [rad]."""
    check_max_tau(max_tau)
    return max_tau * np.cos(_finite_vector(alpha, "alpha"))


def jacobian_alpha(alpha: npt.ArrayLike, ell: npt.ArrayLike) -> FloatArray:
    """J_alpha (n, 3) (eqs. 13, 20, 23): alpha_dot = J_alpha u, rows [sin a / l, -cos a / l, -1]."""
    a = _finite_vector(alpha, "alpha")
    dist = checked_distances(ell, a.size)
    return np.column_stack((np.sin(a) / dist, -np.cos(a) / dist, -np.ones_like(a)))


@dataclass(frozen=True)
class TdoaFeatures:
    """N stacked TDOA features: value tau (n,) [s] clamped to [-A, A], degenerate flags (n,).

    Build with ``TdoaFeatures.measured(tau, max_tau)``; a measured tau up to ``tolerance``
    beyond A is clamped and flagged degenerate, further beyond raises GeometryError.
    """

    tau: FloatArray
    degenerate: npt.NDArray[np.bool_]
    max_tau: float

    @classmethod
    def measured(
        cls, tau: npt.ArrayLike, max_tau: float, tolerance: float = 0.05,
        trusted: npt.ArrayLike | None = None,
    ) -> TdoaFeatures:
        """Features of measured tau (n,) [s] (``clamp_tau``)."""
        clamped, degenerate = clamp_tau(tau, max_tau, tolerance, trusted)
        return cls(clamped, degenerate, float(max_tau))

    @property
    def n(self) -> int:
        return int(self.tau.size)

    @property
    def alpha(self) -> FloatArray:
        """(n,) [rad] in [0, pi]."""
        return np.arccos(self.tau / self.max_tau)

    def interaction(self, ell: npt.ArrayLike) -> FloatArray:
        """J_tau (n, 3) at these features for distances ell (n,) [m] (or one ell for all)."""
        return compiled.tau_rows(self.tau, checked_distances(ell, self.n), self.max_tau)

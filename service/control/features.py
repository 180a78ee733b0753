"""TDOA features and their interaction matrices (Section II of the paper).

A feature owns its value, its interaction-matrix row and its error against a desired value
(ViSP's vpBasicFeature in spirit). N sources are stacked into one ``TdoaFeatures``.

Conventions (Fig. 1): tau = A cos(alpha) [s] (eq. 1), A = d / c; alpha [rad] in [0, pi] (the
sources lie in the front half plane y_M > 0 of the mic frame); u = (vx, vy, wz) is the velocity
of the mic frame expressed in the mic frame; ell [m] is the distance from the mic mid-point to
the source.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from service.control.compiled import tau_rows
from service.errors import GeometryError
from service.messages import FloatArray

_SMALL = 8  # vectors up to this size are checked with plain floats (numpy calls cost more)


def _finite_vector(values: npt.ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1:
        arr = np.atleast_1d(arr)
    if arr.ndim != 1 or arr.size == 0:
        raise GeometryError(f"{name} must be a non-empty 1-D sequence, got shape {arr.shape}")
    finite = all(map(math.isfinite, arr.tolist())) if arr.size <= _SMALL else np.isfinite(arr).all()
    if not finite:
        raise GeometryError(f"{name} contains NaN or Inf: {arr.tolist()}")
    return arr


def _check_max_tau(max_tau: float) -> None:
    if isinstance(max_tau, float) and math.isfinite(max_tau) and max_tau > 0:
        return  # the common case, without numpy's scalar overhead
    if not (np.isfinite(max_tau) and max_tau > 0):
        raise GeometryError(f"A = d / c must be positive and finite, got {max_tau!r}")


def _distances(ell: npt.ArrayLike, n: int) -> FloatArray:
    arr = np.asarray(ell, dtype=float)
    # the common case in one pass: n finite and positive values (NaN fails 0 < v)
    if arr.ndim == 1 and arr.size == n <= _SMALL and all(0.0 < v < math.inf for v in arr.tolist()):
        return arr
    arr = _finite_vector(arr, "ell")
    if arr.size == 1 and n > 1:
        arr = np.full(n, arr[0])
    if arr.size != n:
        raise GeometryError(f"{n} features but {arr.size} distances")
    if any(v <= 0 for v in arr.tolist()):
        raise GeometryError(f"distances ell must be > 0 [m], got {arr.tolist()}")
    return arr


def clamp_tau(
    tau: npt.ArrayLike, max_tau: float, tolerance: float = 0.0
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Clamp measured TDOAs to [-A, A] and flag end-fire (degenerate) features.

    tau : (n,) [s]. Values with A < |tau| <= A (1 + tolerance) are clamped (a measurement a little
    beyond end-fire); beyond that they are physically impossible for this spacing and raise
    GeometryError. Returns (clamped tau (n,) [s], degenerate (n,) bool): a feature is degenerate
    when |tau| >= A, where sin(alpha) = 0 and its interaction row vanishes.
    """
    _check_max_tau(max_tau)
    arr = _finite_vector(tau, "tau")
    limit = max_tau * (1.0 + tolerance)
    if arr.size <= _SMALL:  # a few sources: plain floats, same results as the numpy path
        clamped, degenerate = [], []
        for v in arr.tolist():
            size = abs(v)
            if size > limit:
                raise GeometryError(
                    f"|tau| exceeds A = {max_tau * 1e6:.1f} us (d / c) for tau [us] = "
                    f"{np.round(arr * 1e6, 1).tolist()}"
                )
            clamped.append(min(max(v, -max_tau), max_tau))
            degenerate.append(size >= max_tau)
        return np.array(clamped), np.array(degenerate)
    absolute = np.abs(arr)
    if absolute.max() > limit:
        raise GeometryError(
            f"|tau| exceeds A = {max_tau * 1e6:.1f} us (d / c) for tau [us] = "
            f"{np.round(arr * 1e6, 1).tolist()}"
        )
    clamped = np.minimum(np.maximum(arr, -max_tau), max_tau)  # = np.clip, fewer calls
    return clamped, absolute >= max_tau  # |clamped| >= A exactly when |tau| >= A


def tau_to_alpha(tau: npt.ArrayLike, max_tau: float, tolerance: float = 0.0) -> FloatArray:
    """alpha (n,) [rad] in [0, pi] from tau (n,) [s] (inverse of eq. 1), never NaN."""
    clamped, _ = clamp_tau(tau, max_tau, tolerance)
    return np.arccos(clamped / max_tau)


def alpha_to_tau(alpha: npt.ArrayLike, max_tau: float) -> FloatArray:
    """tau = A cos(alpha) (eq. 1): (n,) [s] from alpha (n,) [rad]."""
    _check_max_tau(max_tau)
    return max_tau * np.cos(_finite_vector(alpha, "alpha"))


def jacobian_alpha(alpha: npt.ArrayLike, ell: npt.ArrayLike) -> FloatArray:
    """J_alpha (n, 3) (eqs. 13, 20, 23): alpha_dot = J_alpha u, rows [sin a / l, -cos a / l, -1]."""
    a = _finite_vector(alpha, "alpha")
    dist = _distances(ell, a.size)
    return np.column_stack((np.sin(a) / dist, -np.cos(a) / dist, -np.ones_like(a)))


def jacobian_tau(tau: npt.ArrayLike, ell: npt.ArrayLike, max_tau: float) -> FloatArray:
    """J_tau (n, 3) (eq. 16): tau_dot = J_tau u [s/s], with alpha in [0, pi].

    Row i: [-(A^2 - tau^2) / (A l), tau sqrt(A^2 - tau^2) / (A l), sqrt(A^2 - tau^2)].
    tau must already lie in [-A, A] (see clamp_tau); at end-fire the row is zero.
    """
    t, _ = clamp_tau(tau, max_tau)
    return _tau_rows(t, _distances(ell, t.size), max_tau)


def _tau_rows(t: FloatArray, dist: FloatArray, max_tau: float) -> FloatArray:
    """J_tau (n, 3) for tau (n,) [s] already in [-A, A] and checked distances (n,) [m]
    (``compiled.tau_rows``)."""
    return tau_rows(np.ascontiguousarray(t), np.ascontiguousarray(dist), max_tau, max_tau**2)


@dataclass(frozen=True)
class TdoaFeatures:
    """N stacked TDOA features: value tau (n,) [s] clamped to [-A, A], degenerate flags (n,).

    Build with ``TdoaFeatures.measured(tau, max_tau)``; a measured tau up to ``tolerance``
    beyond A is clamped and flagged degenerate, further beyond raises GeometryError.
    """

    tau: FloatArray
    degenerate: npt.NDArray[np.bool_]
    max_tau: float
    # J_tau per distance vector: a hop asks for the same one twice (the law, the motion prior)
    _jacobians: dict[tuple[float, ...], FloatArray] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )

    @classmethod
    def measured(cls, tau: npt.ArrayLike, max_tau: float, tolerance: float = 0.05) -> TdoaFeatures:
        clamped, degenerate = clamp_tau(tau, max_tau, tolerance)
        clamped.setflags(write=False)  # the kept Jacobians hold for this tau only
        return cls(clamped, degenerate, max_tau)

    @property
    def n(self) -> int:
        return int(self.tau.size)

    @property
    def alpha(self) -> FloatArray:
        """(n,) [rad] in [0, pi]."""
        return np.arccos(self.tau / self.max_tau)

    def interaction(self, ell: npt.ArrayLike) -> FloatArray:
        """J_tau (n, 3) at these features for distances ell (n,) [m] (or one ell for all);
        read-only (it is kept for the next call with the same distances)."""
        given = np.asarray(ell, dtype=float)
        if given.ndim == 1:  # kept for these values: they passed the checks when it was made
            kept = self._jacobians.get(tuple(given.tolist()))
            if kept is not None:
                return kept
        dist = _distances(given, self.n)
        key = tuple(dist.tolist())
        matrix = self._jacobians.get(key)
        if matrix is None:
            matrix = _tau_rows(self.tau, dist, self.max_tau)  # tau was clamped when built
            matrix.setflags(write=False)
            self._jacobians[key] = matrix
        return matrix

    def error(self, desired: TdoaFeatures) -> FloatArray:
        """e = tau - tau* (n,) [s] (eq. 2)."""
        if desired.n != self.n:
            raise GeometryError(f"{self.n} measured features but {desired.n} desired ones")
        return self.tau - desired.tau

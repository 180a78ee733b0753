"""A plain numpy reference of the control law's hop, written from the paper and the docs, to
hold the compiled one (``service.control.compiled.law_hop``) against.

It shares no code with the product: LAPACK's SVD (``np.linalg.svd``) instead of the compiled
Jacobi one, numpy's broadcasting instead of loops, the mounting's G matrix inverted instead of
the twist formula. Results agree to rounding, not to the bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from service.control.interaction import InteractionStrategy
from service.control.law import ServoLaw
from service.kinematics import DriveModel


@dataclass(frozen=True)
class ReferenceStep:
    """u (3,) mic frame, e (n,) [s], tau_rate (n,) [s/s], twist (3,) base frame, singular
    values, rank, damped, condition number, saturated, gain [1/s], ||e|| [s]."""

    u: np.ndarray
    error: np.ndarray
    tau_rate: np.ndarray
    twist: np.ndarray
    singular_values: np.ndarray
    rank: int
    damped: bool
    condition_number: float
    saturated: bool
    gain: float
    error_norm: float


def j_tau(tau: np.ndarray, ell: np.ndarray, a: float) -> np.ndarray:
    """eq. 16 through alpha: J_tau = -A sin(alpha) J_alpha, J_alpha rows [sin a / l,
    -cos a / l, -1] (eq. 13); at end-fire (|tau| = A) sin(alpha) is 0, not arccos's 1e-16."""
    alpha = np.arccos(np.clip(tau / a, -1.0, 1.0))
    sin = np.where(np.abs(tau) >= a, 0.0, np.sin(alpha))
    j_alpha = np.column_stack((sin / ell, -np.cos(alpha) / ell, -np.ones_like(ell)))
    return -a * sin[:, None] * j_alpha


REFUSALS = ("tau not finite", "tau beyond end-fire", "bad weights", "no weight", "bad distance",
            "zero task")
"""Why the law gives no command, checked in this order (the first that applies)."""


def reference_step(
    law: ServoLaw, tau: np.ndarray, ell: np.ndarray, weights: np.ndarray
) -> ReferenceStep | str:
    """The hop of ``law`` for measured tau (n,) [s], distances ell (n,) [m] and weights (n,),
    or the reason (one of REFUSALS) why the law must refuse it."""
    config, model = law.config, law.interaction
    a = law.max_tau
    tau = np.where(weights == 0.0, np.clip(tau, -a, a), tau)  # an untrusted track's
    if not np.all(np.isfinite(tau)):
        return "tau not finite"
    if not np.all(np.abs(tau) <= a * (1 + config.tau_tolerance)):
        return "tau beyond end-fire"
    if not np.all((weights >= 0) & (weights <= 1)):
        return "bad weights"
    if not np.any(weights > 0):
        return "no weight"
    if not np.all((ell > 0) & np.isfinite(ell)):
        return "bad distance"
    tau = np.clip(tau, -a, a)
    tau_star, ell_star = model.desired.tau, model.desired_distance
    desired = j_tau(tau_star, ell_star, a)
    current = j_tau(tau, ell, a)
    jhat = {
        InteractionStrategy.CURRENT: current,
        InteractionStrategy.DESIRED_DISTANCE: j_tau(tau, ell_star, a),
        InteractionStrategy.DESIRED: desired,
        InteractionStrategy.MEAN: (current + desired) / 2,
    }[model.strategy]
    error = tau - tau_star
    used = weights > 0
    root_w = np.sqrt(weights[used])[:, None]
    task = root_w * (jhat[used] / a) @ law.dof.matrix
    if not np.any(task):
        return "zero task"
    uu, s, vt = np.linalg.svd(task, full_matrices=False)
    mu = config.damping_threshold
    damped = bool(s[-1] < mu)
    rank = int(np.sum(s > config.rank_tolerance * s[0]))
    if damped:
        inverse_s = s / (s**2 + mu**2)
    else:
        inverse_s = np.where(s > config.rank_tolerance * s[0], 1 / np.where(s > 0, s, 1), 0.0)
    pinv = vt.T @ np.diag(inverse_s) @ uu.T
    normalised = float(np.linalg.norm(error[used] / a))
    g = config.adaptive_gain
    if g is None:
        gain = config.gain
    else:
        span = g.at_zero - g.at_infinity
        gain = span * math.exp(-g.slope_at_zero * normalised / span) + g.at_infinity
    q = -gain * pinv @ (root_w[:, 0] * error[used] / a)
    limits = np.array([config.max_angular_speed if ang else config.max_linear_speed
                       for ang in law.dof.angular])
    ratio = float(np.max(np.abs(q) / limits))
    if ratio > 1:
        q = q / ratio
    u = law.dof.matrix @ q
    # the twist v_B such that G_holonomic v_B = u
    twist = np.linalg.solve(law.dof.mounting.base_to_mic_matrix(DriveModel.HOLONOMIC), u)
    if law.dof.model is DriveModel.UNICYCLE:
        twist[1] = 0.0
    condition = float(s[0] / s[-1]) if s[-1] > 0 else 1e16
    return ReferenceStep(u, error, current @ u, twist, s, rank, damped, min(condition, 1e16),
                         ratio > 1, gain, float(np.linalg.norm(error)))

"""The servo stage's arithmetic for one hop in one compiled call (``compiled_step``).

``ServoStep`` keeps a task's constants in the form ``compiled_step.servo_step`` takes them and
turns its outputs into the law's ``VelocityCommand``. Inputs that the Python path would refuse
or hold on are not judged here: ``run`` returns None and the caller takes the Python path
(``ServoLaw.compute_features`` ...), which raises or holds with its own messages.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from service.control import compiled_step as cs
from service.control.compiled import ADAPTIVE, OK
from service.control.interaction import InteractionStrategy
from service.control.law import ServoLaw
from service.kinematics import DriveModel, Mounting
from service.messages import ControlDiagnostics, FloatArray, VelocityCommand

STRATEGY_CODES = {
    InteractionStrategy.CURRENT: cs.STRATEGY_CURRENT,
    InteractionStrategy.DESIRED_DISTANCE: cs.STRATEGY_DESIRED_DISTANCE,
    InteractionStrategy.DESIRED: cs.STRATEGY_DESIRED,
    InteractionStrategy.MEAN: cs.STRATEGY_MEAN,
}


class StepResult(NamedTuple):
    """One hop's command (mic frame), its base-frame twist [m/s, m/s, rad/s] (linear_y 0 on
    a unicycle) and the motion prior tau_rate (n,) [s/s] for the next hop."""

    command: VelocityCommand
    linear_x: float
    linear_y: float
    angular_z: float
    tau_rate: FloatArray


class ServoStep:
    """``ServoLaw.compute_features`` (weighted) + ``predicted_tau_rate`` + ``mic_to_base``
    for measured tau in one ``compiled_step.servo_step`` call per hop."""

    def __init__(self, law: ServoLaw, mounting: Mounting, base_model: DriveModel) -> None:
        model = law.interaction
        self.n = n = model.desired.n
        self._strategy = STRATEGY_CODES[model.strategy]
        self._task, self._all_dof = _task(law, mounting)
        self._unicycle = base_model is DriveModel.UNICYCLE
        # u, e and tau_rate are views of one output buffer per hop (nothing writes it later)
        self._parts = (slice(0, 3), slice(3, 3 + n), slice(3 + n, 3 + 2 * n))
        self._singular_start = 3 + 2 * n
        self._output_size = cs.output_size(n)
        cs.warm_up()  # compiled (or loaded) here, not at the first hop of a real-time loop

    def run(
        self, taus: list[float], weights: list[float], distance: FloatArray, stamp: float
    ) -> StepResult | None:
        """The hop for measured tau (n,) [s], weights (n,) (confidences, 0 for an untrusted
        track) and distances ell (n,) [m]; None when the Python path must judge the inputs
        or the command (non-finite tau, beyond end-fire, bad weights or distances, a zero
        task, a non-finite command or twist)."""
        try:  # one float64 vector: a single argument to pass (``compiled_step``)
            hop = np.array(taus + weights + np.asarray(distance, dtype=np.float64).tolist(),
                           dtype=np.float64)
        except (TypeError, ValueError):  # distances of another shape: the Python path says
            return None
        if hop.shape != (3 * self.n,):
            return None
        out = np.empty(self._output_size)
        (status, rank, n_singular, damped, condition, saturated, gain, error_norm, linear_x,
         linear_y, angular_z) = cs.servo_step(
            hop, self._task, self._strategy, self._all_dof, self._unicycle, out
        )
        if status != OK:
            return None
        start = self._singular_start
        singular = tuple(out[start:start + n_singular].tolist())
        diagnostics = ControlDiagnostics(rank, singular, condition, damped, saturated,
                                         error_norm, gain)
        u_part, error_part, rate_part = self._parts
        command = VelocityCommand(out[u_part], out[error_part], diagnostics, stamp)
        return StepResult(command, linear_x, linear_y, angular_z, out[rate_part])


def _task(law: ServoLaw, mounting: Mounting) -> tuple[FloatArray, bool]:
    """(task vector of ``compiled_step.pack_task``, whether G is the identity) of a law and a
    mounting, with A^2 and the acceptance limit computed as ``features`` computes them."""
    model, max_tau = law.interaction, law.max_tau
    dof, all_dof, rank_tolerance, damping, gain, limits = law.kernel_constants()
    kind, value, at_infinity, slope = gain
    header = {
        cs.MAX_TAU: max_tau, cs.MAX_TAU_SQ: max_tau**2,
        cs.TAU_LIMIT: max_tau * (1.0 + law.config.tau_tolerance),
        cs.RANK_TOLERANCE: rank_tolerance, cs.DAMPING: damping,
        cs.GAIN_KIND: 1.0 if kind == ADAPTIVE else 0.0, cs.GAIN_VALUE: value,
        cs.GAIN_AT_INFINITY: at_infinity, cs.GAIN_SLOPE: slope,
        cs.COS_YAW: math.cos(mounting.yaw), cs.SIN_YAW: math.sin(mounting.yaw),
        cs.OFFSET_X: mounting.offset_x, cs.OFFSET_Y: mounting.offset_y,
        cs.N_DOF: float(dof.shape[1]),
    }
    task = cs.pack_task(header, model.desired.tau, model.desired_distance, model.desired_matrix,
                        limits, dof)
    return task, all_dof

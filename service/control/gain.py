"""Gains of the control law: constant, or adaptive as ViSP's vpAdaptiveGain.

The adaptive gain is lambda(x) = (l0 - linf) exp(-l0' x / (l0 - linf)) + linf, large near the
goal (l0 at x = 0) and small far from it (linf as x -> inf), with slope -l0' at 0. Here x is the
error norm divided by A (||e|| / A, dimensionless: a difference of cosines), so the same gains
suit any microphone spacing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from service.control.compiled import ADAPTIVE, CONSTANT, adaptive_gain
from service.errors import ControlError


@dataclass(frozen=True)
class ConstantGain:
    """lambda [1/s], the same at every error."""

    value: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.value) and self.value > 0):
            raise ControlError(f"gain must be positive and finite, got {self.value!r}")

    def __call__(self, normalised_error: float) -> float:
        return self.value

    @property
    def parameters(self) -> tuple[int, float, float, float]:
        """The gain as ``compiled.weighted_command`` takes it."""
        return CONSTANT, float(self.value), 0.0, 0.0


@dataclass(frozen=True)
class AdaptiveGain:
    """lambda(x) [1/s]: ``at_zero`` l0, ``at_infinity`` linf, ``slope_at_zero`` l0' [1/s]."""

    at_zero: float
    at_infinity: float
    slope_at_zero: float

    def __post_init__(self) -> None:
        values = (self.at_zero, self.at_infinity, self.slope_at_zero)
        if not all(math.isfinite(v) and v > 0 for v in values):
            raise ControlError("adaptive gain parameters must be positive and finite")
        if self.at_zero <= self.at_infinity:
            raise ControlError("adaptive gain needs at_zero > at_infinity (large near the goal)")

    def __call__(self, normalised_error: float) -> float:
        return adaptive_gain(float(normalised_error), *self.parameters[1:])

    @property
    def parameters(self) -> tuple[int, float, float, float]:
        """The gain as ``compiled.weighted_command`` takes it."""
        return ADAPTIVE, float(self.at_zero), float(self.at_infinity), float(self.slope_at_zero)


Gain = ConstantGain | AdaptiveGain

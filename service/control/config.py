"""Configuration of the control stage (one pydantic model, units in every description)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator

from service.control.compiled import ADAPTIVE, CONSTANT
from service.control.interaction import InteractionStrategy


class AdaptiveGainConfig(BaseModel):
    """ViSP-style adaptive gain lambda(||e|| / A)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    at_zero: float = Field(2.0, gt=0, description="gain near the goal [1/s]")
    at_infinity: float = Field(0.4, gt=0, description="gain far from the goal [1/s]")
    slope_at_zero: float = Field(4.0, gt=0, description="slope of lambda at ||e||/A = 0 [1/s]")

    @model_validator(mode="after")
    def _ordered(self) -> AdaptiveGainConfig:
        if self.at_zero <= self.at_infinity:
            raise ValueError("at_zero must exceed at_infinity (large gain near the goal)")
        return self


class ControlConfig(BaseModel):
    """Control law u = -lambda J_hat^+ e (eq. 5) and its safety limits."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    strategy: InteractionStrategy = Field(
        InteractionStrategy.DESIRED_DISTANCE,
        description="interaction-matrix approximation: current | desired-distance | desired | mean",
    )
    gain: float = Field(0.8, gt=0, description="constant gain lambda [1/s]")
    adaptive_gain: AdaptiveGainConfig | None = Field(
        None, description="if set, replaces the constant gain by an adaptive one"
    )
    desired_distance_m: float = Field(
        1.5, gt=0, description="estimate of every source's distance at home, ell* [m]"
    )
    max_linear_speed: float = Field(0.25, gt=0, description="per-axis linear limit [m/s]")
    max_angular_speed: float = Field(0.6, gt=0, description="angular limit [rad/s]")
    damping_threshold: float = Field(
        0.02,
        ge=0,
        description="damped least squares below this smallest singular value of J_hat / A "
        "[1/m or 1/rad]; 0 disables damping",
    )
    rank_tolerance: float = Field(
        1e-6, gt=0, lt=1, description="singular values below this fraction of the largest are 0 [1]"
    )
    tau_tolerance: float = Field(
        0.05,
        ge=0,
        le=0.5,
        description="a measured |tau| up to A (1 + this) is clamped to end-fire; beyond, rejected "
        "[1]",
    )

    @property
    def gain_parameters(self) -> tuple[int, float, float, float]:
        """The gain as ``compiled`` takes it: (CONSTANT, lambda, 0, 0), or (ADAPTIVE, l0, linf,
        l0') for lambda(x) = (l0 - linf) exp(-l0' x / (l0 - linf)) + linf [1/s] at x = ||e|| / A
        (ViSP's vpAdaptiveGain: large near the goal, small far from it; ``compiled.adaptive_gain``).
        """
        g = self.adaptive_gain
        if g is None:
            return CONSTANT, self.gain, 0.0, 0.0
        return ADAPTIVE, g.at_zero, g.at_infinity, g.slope_at_zero

"""Configuration of the TDOA tracker (pydantic v2, frozen, units in every description)."""

from __future__ import annotations

import enum

from pydantic import BaseModel, ConfigDict, Field, field_validator

from service.dsp.config import GccPhatConfig


class AssociationMode(enum.Enum):
    """How peaks get their source identity."""

    IDENTIFIED = "identified"  # each source played alone first; tau + spectral signature learned
    BAND_CODED = "band_coded"  # each source owns a frequency band: one GCC per band


class TrackerConfig(BaseModel):
    """Kalman tracks on (tau, tau_dot), gating, global assignment, coasting and loss."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    mode: AssociationMode = Field(AssociationMode.IDENTIFIED, description="identity model")
    source_bands_hz: tuple[tuple[float, float], ...] = Field(
        (), description="band-coded mode: (low, high) [Hz] of each source, identification order"
    )
    rate_noise_free: float = Field(
        3e-4, gt=0.0,
        description="random walk of tau_dot without motion input [s/s per sqrt(s)]",
    )
    rate_noise_aided: float = Field(
        3e-5, gt=0.0,
        description="random walk of the tau_dot residual when tau_rate is given [s/s per sqrt(s)]",
    )
    tau_noise: float = Field(
        2e-6, ge=0.0, description="random walk of tau itself [s per sqrt(s)]"
    )
    measurement_std_s: float = Field(
        8e-6, gt=0.0, description="std of one peak's tau at full confidence height [s]"
    )
    full_confidence_height: float = Field(
        0.12, gt=0.0, le=1.0,
        description="GCC peak height giving confidence 1 (3 equal white sources give ~0.15) [1]",
    )
    min_height: float = Field(
        0.02, ge=0.0, le=1.0, description="peaks lower than this are ignored [1]"
    )
    min_relative_height: float = Field(
        0.15, ge=0.0, le=1.0,
        description="... and so are peaks lower than this fraction of the hop's highest: a "
        "strong source's sidelobes reach ~0.12 of its peak [1]",
    )
    min_relative_height_cleaned: float = Field(
        0.03, ge=0.0, le=1.0,
        description="... when the front-end removed the sidelobes (gcc.clean_sidelobes): a "
        "source 0.5 m away is ~18x higher than one 2.3 m away [1]",
    )
    gate_sigmas: float = Field(
        4.0, gt=0.0, description="gate on the normalised innovation |z - z_pred| / sqrt(S) [1]"
    )
    gate_min_s: float = Field(
        20e-6, ge=0.0, description="the gate half-width is never below this [s]"
    )
    gate_max_s: float = Field(
        62.5e-6, gt=0.0, description="the gate half-width is never above this [s]"
    )
    merge_separation_s: float = Field(
        90e-6, ge=0.0,
        description="two live tracks predicted closer than this share one merged peak whose "
        "position is biased: both coast on their prediction instead [s]",
    )
    interference_separation_s: float = Field(
        160e-6, ge=0.0,
        description="tracks closer than this (~2.5 samples) see peaks biased by each other [s]",
    )
    interference_inflation: float = Field(
        25.0, ge=1.0,
        description="... so their measurement variance is multiplied by this [1]",
    )
    joint_refinement: bool = Field(
        True, description="refine the peaks given to tracks jointly, removing the bias each "
        "source's correlation lobe puts on the others",
    )
    likelihood_cost: bool = Field(
        True, description="assignment cost y^2/S + ln(S/S_best) (the Gaussian negative "
        "log-likelihood) instead of y^2/S, which favours weak peaks at equal distance",
    )
    signature_weight: float = Field(
        4.0, ge=0.0,
        description="cost of a full spectral-signature mismatch, in squared sigmas [1]",
    )
    init_std_s: float = Field(
        8e-6, gt=0.0, description="std of tau when a track starts from identification [s]"
    )
    init_rate_std: float = Field(
        5e-5, gt=0.0, description="std of tau_dot when a track starts [s/s]"
    )
    max_rate: float = Field(
        2e-3, gt=0.0, description="|tau_dot| estimates are clipped to this [s/s]"
    )
    lost_after_s: float = Field(
        1.0, gt=0.0, description="coasting longer than this makes a track lost [s]"
    )
    merged_lost_after_s: float = Field(
        3.0, gt=0.0,
        description="... but a track merged with another one, a peak heard near them and the "
        "array moving, only after this long (they will part; lost, they re-acquire any free "
        "peak) [s]",
    )
    reacquire_height: float = Field(
        0.08, ge=0.0, le=1.0,
        description="a lost track restarts only on an unclaimed peak at least this high [1]",
    )
    reacquire_relative: float = Field(
        0.25, ge=0.0, le=1.0,
        description="... and at least this fraction of the hop's highest peak (a strong "
        "source's sidelobes reach ~0.12 of it) [1]",
    )
    teach_max_jump_samples: float = Field(
        0.25, ge=0.0,
        description="teaching: a source whose median tau with all sources playing is farther "
        "than this from its tau identified alone at the home takes the identified tau (its "
        "track jumped to a reflection, e.g. the floor/ceiling image pair); 0 = off "
        "[samples: 15.6 us at 16 kHz, 5.2 us at 48 kHz]",
    )
    identification_settle_hops: int = Field(
        4, ge=0, description="hops ignored at the start of each source's identification"
    )
    onset_match_s: float = Field(
        25e-6, gt=0, le=1e-3,
        description="identification after a silence: a hop's peak counts as the source's when "
        "within this of the TDOA of its onset [s]",
    )

    @field_validator("source_bands_hz")
    @classmethod
    def _bands(cls, bands: tuple[tuple[float, float], ...]) -> tuple[tuple[float, float], ...]:
        for low, high in bands:
            if not 0 <= low < high:
                raise ValueError(f"band ({low}, {high}) must satisfy 0 <= low < high [Hz]")
        return bands


class TdoaConfig(BaseModel):
    """The whole TDOA stage: GCC-PHAT front-end plus tracker."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    gcc: GccPhatConfig = Field(default_factory=GccPhatConfig, description="front-end")
    tracker: TrackerConfig = Field(default_factory=TrackerConfig, description="tracks")

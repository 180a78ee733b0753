"""Configuration of beacon mode (pydantic v2, frozen, units in every description).

In beacon mode every loudspeaker loops its own known code (``service.beacons.codes``); the
front-end (``service.beacons.frontend``) matched-filters each microphone against each code
and takes the first arrival as the direct path. The defaults are for 16 kHz audio.
"""

from __future__ import annotations

import enum

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from service.errors import ConfigError


class CodeFamily(enum.Enum):
    """How each source's code is made (``service.beacons.codes``)."""

    # the band's bins with Zadoff-Chu phases, root index + 1: flat band, ideal periodic
    # autocorrelation and constant cross-correlation magnitude inside the band
    ZADOFF_CHU = "zadoff_chu"
    GOLD = "gold"  # a Gold sequence (period 2^n - 1, n odd), band-limited
    KASAMI = "kasami"  # a sequence of the small Kasami set (period 2^n - 1, n even), band-limited


class BeaconsConfig(BaseModel):
    """The ``[beacons]`` table: the codes the loudspeakers loop and how their first arrivals
    are detected."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    enabled: bool = Field(
        False,
        description="beacon mode: every source loops its code (``aural-servo beacons``) and "
        "the service matched-filters them, with no identification phase",
    )
    family: CodeFamily = Field(
        CodeFamily.ZADOFF_CHU, description="code family: zadoff_chu | gold | kasami"
    )
    period_samples: int = Field(
        2048, ge=256, le=65536,
        description="code period, also the coherent integration window [samples at the "
        "source's rate; 2048 = 128 ms at 16 kHz]; gold: 2^n - 1 with n odd, kasami: 2^n - 1 "
        "with n even",
    )
    band_hz: tuple[float, float] = Field(
        (500.0, 7000.0),
        description="(low, high) band the codes occupy [Hz]; high below the Nyquist rate",
    )
    edge_hz: float = Field(
        250.0, gt=0,
        description="width of the raised-cosine taper at each band edge [Hz]: lowers the "
        "matched filter's time sidelobes",
    )
    level_dbfs: float = Field(
        -15.0, le=-3.0,
        description="RMS level of the written beacon files [dBFS]; their peaks stay below "
        "full scale",
    )
    detection_snr_db: float = Field(
        10.0, gt=0,
        description="a code counts as heard at a microphone when its strongest arrival is "
        "this far above the matched filter's noise floor [dB power]",
    )
    first_path_snr_db: float = Field(
        9.0, gt=0,
        description="the direct path is the first arrival at least this far above the noise "
        "floor [dB power] ...",
    )
    first_path_relative_db: float = Field(
        -6.0, lt=0,
        description="... and at least this far relative to the strongest arrival [dB power] "
        "(the direct path is the strongest single path; the matched filter's floor before "
        "it, the other codes' reverberant cross talk, rises towards it and holds peaks "
        "within 10 dB of the strongest in a small reverberant room)",
    )
    cancel_above_db: float | None = Field(
        10.0, gt=0,
        description="each code's arrivals this far above its matched filter's mean power are "
        "taken out of the other codes' outputs before detection (their cross talk) [dB "
        "power]; None = no cancellation",
    )
    cancel_within_db: float = Field(
        20.0, gt=0,
        description="... if also within this of that code's strongest arrival [dB power] (a "
        "weaker tap may be another code's leak)",
    )
    power_memory_s: float = Field(
        0.1, ge=0, le=2,
        description="arrivals are detected in the matched filters' power averaged over hops "
        "with this time constant [s] (their phases stay this hop's); 0 = this hop's only",
    )
    search_back_s: float = Field(
        0.012, gt=0, le=0.05,
        description="the direct path is searched this far before the strongest arrival [s] "
        "(a reflection can be stronger than the direct path, never earlier)",
    )
    noise_window_s: float = Field(
        0.016, gt=0, le=0.05,
        description="the noise floor is the median power over this window just before the "
        "search [s]",
    )
    arrival_tolerance_s: float = Field(
        60e-6, ge=0, le=1e-3,
        description="the two microphones' arrivals may differ by the pair's largest delay "
        "d / c plus this [s]; more means they are not the same path",
    )
    gate_s: float = Field(
        125e-6, ge=0, le=1e-3,
        description="a tracked source's direct path is looked for this far around where its "
        "track predicts it [s] ...",
    )
    gate_snr_db: float = Field(
        4.0, gt=0,
        description="... and taken there when it is this far above the noise floor on both "
        "microphones [dB power], if the search from the strongest arrival finds no earlier "
        "one",
    )
    gate_hold_s: float = Field(
        0.25, ge=0, le=2,
        description="a track predicts its direct path for this long after it was last found "
        "[s]",
    )
    pair_balance_db: float = Field(
        6.0, gt=0,
        description="the two microphones' first arrivals are one path only if their SNRs "
        "are within this of each other [dB power] (the direct path reaches microphones 0.2 m "
        "apart at nearly one level)",
    )
    full_confidence_snr_db: float = Field(
        14.0, gt=0,
        description="first-path SNR giving confidence 1 (confidence 0 at first_path_snr_db) "
        "[dB power]",
    )
    tau_smoothing: float = Field(
        0.3, gt=0, le=1,
        description="a hop's TDOA within a sample of the last hop's (moved by the expected "
        "rate) moves it by this fraction of the difference [1]; 1 = no smoothing",
    )
    lost_after_s: float = Field(
        1.0, gt=0,
        description="a source not detected for this long is lost; before, it coasts on its "
        "last TDOA with confidence 0 [s]",
    )

    @field_validator("band_hz")
    @classmethod
    def _band(cls, band: tuple[float, float]) -> tuple[float, float]:
        low, high = band
        if not 0 < low < high:
            raise ValueError(f"band ({low}, {high}) must satisfy 0 < low < high [Hz]")
        return band

    @model_validator(mode="after")
    def _consistent(self) -> BeaconsConfig:
        if 2 * self.edge_hz >= self.band_hz[1] - self.band_hz[0]:
            raise ValueError("edge_hz must be less than half the band's width")
        if self.family is not CodeFamily.ZADOFF_CHU:
            degree = (self.period_samples + 1).bit_length() - 1
            if (1 << degree) != self.period_samples + 1:
                raise ValueError(
                    f"period_samples must be 2^n - 1 for {self.family.value} codes "
                    f"(e.g. 2047), got {self.period_samples}"
                )
            parity_ok = degree % 2 == (1 if self.family is CodeFamily.GOLD else 0)
            if not parity_ok:
                kind = "odd" if self.family is CodeFamily.GOLD else "even"
                raise ValueError(
                    f"period_samples 2^{degree} - 1: {self.family.value} codes need n {kind}"
                )
        if self.first_path_snr_db > self.detection_snr_db:
            raise ValueError("first_path_snr_db must not exceed detection_snr_db")
        return self

    def check_rate(self, sample_rate: int) -> None:
        """ConfigError unless the codes fit audio at ``sample_rate`` [Hz]: the band below the
        Nyquist rate, the search and noise windows within half a period."""
        if self.band_hz[1] >= sample_rate / 2:
            raise ConfigError(
                f"beacons.band_hz: the upper edge {self.band_hz[1]:g} Hz is not below the "
                f"Nyquist rate {sample_rate / 2:g} Hz of source.sample_rate"
            )
        period_s = self.period_samples / sample_rate
        if self.search_back_s + self.noise_window_s >= period_s / 2:
            windows = self.search_back_s + self.noise_window_s
            raise ConfigError(
                f"beacons: search_back_s + noise_window_s ({windows:g} s) must be less than "
                f"half the code period ({period_s:g} s at {sample_rate} Hz)"
            )

"""Configuration of the GCC-PHAT front-end (pydantic v2, frozen, units in every description)."""

from __future__ import annotations

import enum

from pydantic import BaseModel, ConfigDict, Field, model_validator

from service.dsp.fft import FftBackend, fft_curve_length


class Weighting(enum.Enum):
    """Frequency weighting of the generalised cross-correlation."""

    PHAT = "phat"  # G / (|G| + eps): every bin counts equally (Knapp & Carter 1976)
    NONLIN = "nonlin"  # GCC-NONLIN of BSS Locate (Blandin et al. 2012): 1 - tanh(a sqrt(2 - 2 cos))


class LagCurveMethod(enum.Enum):
    """How the correlation is evaluated on the coarse lag grid (PHAT; the same values to float32
    rounding)."""

    AUTO = "auto"  # FFT when FFTW is the backend and the basis would exceed 1 MiB, else basis
    BASIS = "basis"  # products with a precomputed cos/sin basis of the lags >= 0
    FFT = "fft"  # one zero-padded inverse FFT of length frame_length / grid_step (FFTW only)


class GccPhatConfig(BaseModel):
    """Windowed FFT per hop, PHAT weighting, recursive averaging and multi-peak extraction.

    Defaults (16 kHz): a 2048-sample Hann window (128 ms) resolves three white sources far better
    than 1024 (a study before this repository: 57 % vs 24 % all-three at RT60 300 ms) and a 512
    hop (32 ms, 75 % overlap) gives the control loop 31 estimates per second.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    frame_length: int = Field(2048, ge=64, le=65536, description="analysis window [samples]")
    hop: int = Field(512, ge=16, le=65536, description="hop between analysis windows [samples]")
    weighting: Weighting = Field(Weighting.PHAT, description="cross-spectrum weighting")
    phat_epsilon: float = Field(
        1e-3, ge=0.0, le=1.0,
        description="PHAT regularisation, relative to the mean |cross-spectrum| [1]",
    )
    band_hz: tuple[float, float] = Field(
        (50.0, 8000.0), description="frequency band used (low, high) [Hz]; clipped to Nyquist"
    )
    forgetting: float = Field(
        0.9, ge=0.0, lt=1.0,
        description="recursive averaging of the cross-spectrum per hop [1]; 0 = no memory",
    )
    min_forgetting: float = Field(
        0.3, ge=0.0, lt=1.0,
        description="smallest forgetting factor used when tau moves fast [1]",
    )
    smear_budget_s: float = Field(
        15e-6, gt=0.0,
        description="tolerated drift of tau within the averaging memory [s]; sets the adaptive "
        "forgetting factor 1 - |tau_dot| hop / budget from the expected tau rate",
    )
    grid_step_samples: float = Field(
        0.25, gt=0.0, le=1.0,
        description="coarse lag-grid step before sub-sample refinement [samples]",
    )
    margin_samples: float = Field(
        1.5, ge=0.0, le=16.0, description="search beyond |tau| <= d/c by this much [samples]"
    )
    fft_backend: FftBackend = Field(
        FftBackend.AUTO,
        description="FFT library: 'auto' (FFTW when pyFFTW is installed, else scipy), 'fftw' "
        "or 'scipy'; the same spectra to float32 rounding, FFTW 2-3x faster",
    )
    lag_curve: LagCurveMethod = Field(
        LagCurveMethod.AUTO,
        description="coarse lag-grid evaluation: 'auto', 'basis' or 'fft' (FFTW, a grid step "
        "dividing the frame into a longer transform)",
    )
    max_peaks: int = Field(6, ge=1, le=64, description="peaks returned per hop, highest first")
    clean_sidelobes: bool = Field(
        True,
        description="PHAT: remove each found peak's correlation lobe before picking the next "
        "(CLEAN), so that a loud source's sidelobes do not hide a weak source",
    )
    clean_subgrid_height: float = Field(
        0.5, gt=0.0, le=1.0,
        description="CLEAN removes peaks at least this high at their refined lag and height "
        "(a near source's lobe then leaves ~1 % beside it instead of ~7 %) [1]",
    )
    min_peak_separation_samples: float = Field(
        1.0, gt=0.0, description="minimum distance between returned peaks [samples]"
    )
    min_relative_height: float = Field(
        0.02, ge=0.0, le=1.0, description="drop peaks lower than this fraction of the highest [1]"
    )
    signature_bands: int = Field(
        16, ge=1, le=128, description="number of equal-width bands of the spectral signature"
    )
    silence_rms: float = Field(
        1e-5, ge=0.0, description="a channel with RMS (mean removed) below this is silent/DC [FS]"
    )
    clip_level: float = Field(
        0.999, gt=0.0, description="|sample| at or above this is clipped [FS]"
    )
    max_clipped_fraction: float = Field(
        0.001, ge=0.0, le=1.0, description="more clipped samples than this fraction: bad frame [1]"
    )

    @classmethod
    def for_sample_rate(cls, sample_rate: int, **overrides: object) -> GccPhatConfig:
        """The defaults at another rate: the same 128 ms window and 32 ms hop, band to Nyquist.

        At 48 kHz the band (50 Hz - 24 kHz) is three times that of 16 kHz, and the correlation
        peak three times narrower: reflections bias it far less (docs/experiments.md, "Sample
        rate": at gamma = 0.7 the static tau bias near the Fig. 4 home falls from 3-17 us to
        0-2.5 us). The lag grid stays a quarter sample: a half-sample grid halves the lag
        curve's cost and kept the bench's figures, but its one Newton step leaves up to ~0.7 us
        of the peak's shape in the refined lag, and at the weakly conditioned Fig. 4 home that
        moved the converged pose by centimetres.
        """
        values: dict[str, object] = {
            "frame_length": round(2048 * sample_rate / 16000),
            "hop": round(512 * sample_rate / 16000),
            "band_hz": (50.0, sample_rate / 2.0),
        }
        values.update(overrides)
        return cls.model_validate(values)

    @model_validator(mode="after")
    def _consistent(self) -> GccPhatConfig:
        if self.hop > self.frame_length:
            raise ValueError("hop must not exceed frame_length")
        if not self.band_hz[0] < self.band_hz[1]:
            raise ValueError("band_hz must be (low, high) with low < high [Hz]")
        if self.min_forgetting > self.forgetting:
            raise ValueError("min_forgetting must not exceed forgetting")
        if self.lag_curve is LagCurveMethod.FFT:
            self._check_fft_curve()
        return self

    def _check_fft_curve(self) -> None:
        """What ``lag_curve = 'fft'`` needs that the section alone tells (whether pyFFTW is
        installed, and the band and lag range, are judged when the front-end is built)."""
        if self.weighting is not Weighting.PHAT:
            raise ValueError(f"lag_curve = 'fft' serves weighting 'phat' only, not "
                             f"'{self.weighting.value}'")
        if self.fft_backend is FftBackend.SCIPY:
            raise ValueError("lag_curve = 'fft' needs fft_backend 'fftw' or 'auto' (pyFFTW)")
        if fft_curve_length(self.frame_length, self.grid_step_samples) is None:
            raise ValueError(f"lag_curve = 'fft': grid_step_samples {self.grid_step_samples} "
                             f"must divide the {self.frame_length}-sample frame into a longer "
                             "transform of even length (0.25 or 0.5, not 1)")

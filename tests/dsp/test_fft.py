"""The FFT backends (FFTW, scipy) and the two lag-curve methods (basis, inverse FFT) agree."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from pydantic import ValidationError

import service.dsp.fft as fft_module
from service.dsp.compiled import lag_curve
from service.dsp.config import GccPhatConfig
from service.dsp.fft import (
    FftBackend,
    StereoSpectra,
    fft_curve_length,
    fft_curve_refusal,
    fftw_installed,
    resolve_backend,
)
from service.dsp.gcc_phat import GccPhat
from service.errors import ConfigError

# pyFFTW is in the test extra: CI runs these; a scipy-only install skips them, and says so
needs_fftw = pytest.mark.skipif(not fftw_installed(), reason="pyFFTW is not installed")

MAX_TAU = 0.2 / 343.0


def _pair(n: int, lead: int, seed: int = 0) -> np.ndarray:
    """(n, 2) float32 white noise at 0.1 FS, microphone 2 ``lead`` samples late, plus noise."""
    rng = np.random.default_rng(seed)
    s = (0.1 * rng.standard_normal(n + 64)).astype(np.float32)
    late = 0.7 * s[32 - lead : 32 - lead + n] + 0.03 * rng.standard_normal(n)
    return np.stack([s[32 : 32 + n], late.astype(np.float32)], axis=1)


@needs_fftw
def test_fftw_and_scipy_spectra_agree_to_float32_rounding() -> None:
    frame = _pair(2048, 3)
    window = np.hanning(2049)[:2048].astype(np.float32)
    fast = StereoSpectra(window, FftBackend.FFTW)(frame).copy()
    ref = StereoSpectra(window, FftBackend.SCIPY)(frame)
    assert fast.dtype == ref.dtype == np.complex64
    assert np.abs(fast - ref).max() <= 1e-5 * np.abs(ref).max()
    want = np.fft.rfft(frame.T.astype(np.float64) * window, axis=1)
    assert np.abs(fast - want).max() <= 1e-5 * np.abs(want).max()


@needs_fftw
@pytest.mark.parametrize(("fs", "grid", "band"), [
    (16000, 0.25, (50.0, 8000.0)), (48000, 0.25, (50.0, 24000.0)),
    (48000, 0.5, (50.0, 24000.0)), (16000, 0.5, (300.0, 5000.0)),  # a band inside the spectrum
])
def test_fft_lag_curve_equals_the_basis_product(fs: int, grid: float,
                                                band: tuple[float, float]) -> None:
    overrides = {"grid_step_samples": grid, "band_hz": band}
    fast = GccPhat(GccPhatConfig.for_sample_rate(fs, lag_curve="fft", **overrides), fs, MAX_TAU)
    ref = GccPhat(GccPhatConfig.for_sample_rate(fs, lag_curve="basis", **overrides), fs, MAX_TAU)
    assert fast.curve_by_fft and not ref.curve_by_fft
    frame = _pair(fast.config.frame_length, 5 * fs // 16000)
    for _ in range(3):  # averaged over hops: the same state in both
        got, want = fast.process(frame), ref.process(frame)
    curve = fast.curve(fast._gv)
    assert curve.shape == fast.lags.shape
    assert np.abs(curve - lag_curve(ref._half_basis, ref._gv)).max() < 1e-6
    assert got.taus == pytest.approx(want.taus, abs=1e-10)  # 0.1 ns
    assert got.heights == pytest.approx(want.heights, abs=1e-6)
    assert got.taus[0] == pytest.approx(5 / 16000, abs=2e-6)


@needs_fftw
def test_auto_takes_the_fft_curve_where_the_basis_leaves_the_caches() -> None:
    at48 = GccPhat(GccPhatConfig.for_sample_rate(48000), 48000, MAX_TAU)
    at16 = GccPhat(GccPhatConfig.for_sample_rate(16000), 16000, MAX_TAU)
    assert at48.fft_backend is FftBackend.FFTW and at48.curve_by_fft  # 2.9 MB basis
    assert not at16.curve_by_fft  # 0.35 MB: the product is as fast
    scipy_only = GccPhat(GccPhatConfig.for_sample_rate(48000, fft_backend="scipy"), 48000,
                         MAX_TAU)
    assert scipy_only.fft_backend is FftBackend.SCIPY and not scipy_only.curve_by_fft
    # a lag range beyond half the transform: AUTO falls back to the basis, 'fft' says why
    wide = {"frame_length": 512, "hop": 128, "margin_samples": 16.0}
    far = 250 / 48000  # 250 samples: 0.25-sample grid steps reach past 2048 / 2
    assert not GccPhat(GccPhatConfig.for_sample_rate(48000, **wide), 48000, far).curve_by_fft
    with pytest.raises(ConfigError, match="lag range"):
        GccPhat(GccPhatConfig.for_sample_rate(48000, lag_curve="fft", **wide), 48000, far)


def test_the_config_refuses_an_fft_curve_the_section_rules_out() -> None:
    with pytest.raises(ValidationError, match="needs fft_backend 'fftw' or 'auto'"):
        GccPhatConfig(lag_curve="fft", fft_backend="scipy")
    with pytest.raises(ValidationError, match=r"grid_step_samples 0\.3 must divide"):
        GccPhatConfig(lag_curve="fft", grid_step_samples=0.3)
    with pytest.raises(ValidationError, match="serves weighting 'phat' only"):
        GccPhatConfig(lag_curve="fft", weighting="nonlin")


def test_an_fft_curve_without_pyfftw_is_refused_when_built(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(fft_module, "_fftw_import_error", lambda: "No module named 'pyfftw'")
    with pytest.raises(ConfigError, match="it needs FFTW"):
        GccPhat(GccPhatConfig(lag_curve="fft"), 16000, MAX_TAU)


def test_the_fft_curve_length_and_its_refusals() -> None:
    assert fft_curve_length(2048, 0.25) == 8192
    assert fft_curve_length(2048, 1.0) is None  # no longer transform: the Nyquist bin differs
    assert fft_curve_length(2048, 0.3) is None
    assert fft_curve_refusal(2048, 0.25, 7, 1000, 44) is None
    assert "DC" in str(fft_curve_refusal(2048, 0.25, 0, 1000, 44))
    assert "lag range" in str(fft_curve_refusal(2048, 0.25, 7, 1000, 5000))


def test_fftw_asked_for_but_missing_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(fft_module, "_fftw_import_error", lambda: "No module named 'pyfftw'")
    assert resolve_backend(FftBackend.AUTO) is FftBackend.SCIPY
    with pytest.raises(ConfigError, match=r"pip install 'aural-servo\[fftw\]'.*No module"):
        resolve_backend(FftBackend.FFTW)


@pytest.mark.parametrize("backend", ["auto", "scipy"])
def test_a_copied_front_end_plans_again_and_gives_the_same_peaks(backend: str) -> None:
    gcc = GccPhat(GccPhatConfig.for_sample_rate(48000, fft_backend=backend), 48000, MAX_TAU)
    frame = _pair(gcc.config.frame_length, 7)
    gcc.process(frame)
    twin = copy.deepcopy(gcc)
    a, b = gcc.process(frame), twin.process(frame)
    assert a.taus.size and np.array_equal(a.taus, b.taus)
    assert np.array_equal(a.heights, b.heights)
    assert twin.fft_backend is gcc.fft_backend

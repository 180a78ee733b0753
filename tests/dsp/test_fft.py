"""The FFT backends (FFTW, scipy) and the two lag-curve methods (basis, inverse FFT) agree."""

from __future__ import annotations

import copy

import numpy as np
import pytest

import service.dsp.fft as fft_module
from service.dsp.compiled import lag_curve
from service.dsp.config import GccPhatConfig, LagCurveMethod
from service.dsp.fft import FftBackend, StereoSpectra, fft_curve_length, resolve_backend
from service.dsp.gcc_phat import GccPhat
from service.errors import ConfigError

pytest.importorskip("pyfftw")  # in the test extra: CI always runs these

MAX_TAU = 0.2 / 343.0


def _pair(n: int, lead: int, seed: int = 0) -> np.ndarray:
    """(n, 2) float32 white noise at 0.1 FS, microphone 2 ``lead`` samples late, plus noise."""
    rng = np.random.default_rng(seed)
    s = (0.1 * rng.standard_normal(n + 64)).astype(np.float32)
    late = 0.7 * s[32 - lead : 32 - lead + n] + 0.03 * rng.standard_normal(n)
    return np.stack([s[32 : 32 + n], late.astype(np.float32)], axis=1)


def test_fftw_and_scipy_spectra_agree_to_float32_rounding() -> None:
    frame = _pair(2048, 3)
    window = np.hanning(2049)[:2048].astype(np.float32)
    fast = StereoSpectra(window, FftBackend.FFTW)(frame).copy()
    ref = StereoSpectra(window, FftBackend.SCIPY)(frame)
    assert fast.dtype == ref.dtype == np.complex64
    assert np.abs(fast - ref).max() <= 1e-5 * np.abs(ref).max()
    want = np.fft.rfft(frame.T.astype(np.float64) * window, axis=1)
    assert np.abs(fast - want).max() <= 1e-5 * np.abs(want).max()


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
    curve = fast._curve(fast._gv)
    assert curve.shape == fast.lags.shape
    assert np.abs(curve - lag_curve(ref._half_basis, ref._gv)).max() < 1e-6
    assert got.taus == pytest.approx(want.taus, abs=1e-10)  # 0.1 ns
    assert got.heights == pytest.approx(want.heights, abs=1e-6)
    assert got.taus[0] == pytest.approx(5 / 16000, abs=2e-6)


def test_auto_takes_the_fft_curve_where_the_basis_leaves_the_caches() -> None:
    at48 = GccPhat(GccPhatConfig.for_sample_rate(48000), 48000, MAX_TAU)
    at16 = GccPhat(GccPhatConfig.for_sample_rate(16000), 16000, MAX_TAU)
    assert at48.fft_backend is FftBackend.FFTW and at48.curve_by_fft  # 2.9 MB basis
    assert not at16.curve_by_fft  # 0.35 MB: the product is as fast
    scipy_only = GccPhat(GccPhatConfig.for_sample_rate(48000, fft_backend="scipy"), 48000,
                         MAX_TAU)
    assert scipy_only.fft_backend is FftBackend.SCIPY and not scipy_only.curve_by_fft


def test_the_fft_curve_refuses_what_it_cannot_do() -> None:
    with pytest.raises(ConfigError, match="needs FFTW"):
        GccPhat(GccPhatConfig(lag_curve="fft", fft_backend="scipy"), 16000, MAX_TAU)
    with pytest.raises(ConfigError, match="grid step"):
        GccPhat(GccPhatConfig(lag_curve="fft", grid_step_samples=0.3), 16000, MAX_TAU)
    assert fft_curve_length(2048, 0.25) == 8192
    assert fft_curve_length(2048, 1.0) is None  # no longer transform: the Nyquist bin differs
    assert fft_curve_length(2048, 0.3) is None


def test_fftw_asked_for_but_missing_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(fft_module, "fftw_installed", lambda: False)
    assert resolve_backend(FftBackend.AUTO) is FftBackend.SCIPY
    with pytest.raises(ConfigError, match=r"pip install 'aural-servo\[fftw\]'"):
        resolve_backend(FftBackend.FFTW)


def test_a_copied_front_end_plans_again_and_gives_the_same_peaks() -> None:
    gcc = GccPhat(GccPhatConfig.for_sample_rate(48000), 48000, MAX_TAU)
    frame = _pair(gcc.config.frame_length, 7)
    gcc.process(frame)
    twin = copy.deepcopy(gcc)
    a, b = gcc.process(frame), twin.process(frame)
    assert np.array_equal(a.taus, b.taus) and np.array_equal(a.heights, b.heights)
    assert LagCurveMethod("auto") is LagCurveMethod.AUTO

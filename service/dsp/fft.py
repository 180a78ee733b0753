"""FFT plans of the front-end: the microphones' spectra and the lag curve, once per hop.

With pyFFTW installed (``pip install 'aural-servo[fftw]'``; FFTW 3 is GPL-licensed, which is
why it is an extra) the transforms run on FFTW plans made at construction (a few ms, never
inside a hop); without it, on scipy.fft. On the 2-vCPU build machine (one core, warm caches,
2026-12-17): the two channels' float32 rfft of a 6144-sample window take 24 us with FFTW
against 61-67 us with scipy (2048 samples: 11 against 23 us), and the lag curve of the 48 kHz
defaults (237 lags x 3066 bins), as one zero-padded inverse FFT of 24576 points, 74 us against
92-105 us for the product with the 2.9 MB lag basis, which does not stay in the caches between
hops.

Both transforms write into buffers they own: a result is valid until the next call.
"""

from __future__ import annotations

import enum
import functools

import numpy as np
import numpy.typing as npt
import scipy.fft

from service.errors import ConfigError

FloatArray = npt.NDArray[np.float64]

# Estimated plans, not measured ones: FFTW_MEASURE times candidate algorithms, so two processes
# can choose different plans that round differently, and a campaign run would then depend on
# the process it ran in (the test that a run is identical in any process failed). Measured
# plans were 10-35 % faster here (the 24576-point c2r 53 against 74 us).
_PLANNER = ("FFTW_ESTIMATE",)


class FftBackend(enum.Enum):
    """Which library computes the front-end's FFTs."""

    AUTO = "auto"  # FFTW when pyFFTW is installed, else scipy
    FFTW = "fftw"  # pyFFTW; a ConfigError when it is not installed
    SCIPY = "scipy"  # scipy.fft (pocketfft)


@functools.cache
def _fftw_import_error() -> str | None:
    """None when pyFFTW imports, else why not (a broken build fails at import, not at find)."""
    try:
        import pyfftw  # noqa: F401
    except ImportError as exc:
        return str(exc) or type(exc).__name__
    return None


def fftw_installed() -> bool:
    """Whether pyFFTW can be imported (tried once per process)."""
    return _fftw_import_error() is None


def resolve_backend(backend: FftBackend) -> FftBackend:
    """AUTO resolved to FFTW or SCIPY; FFTW refused with a clear message when not importable."""
    if backend is FftBackend.AUTO:
        return FftBackend.FFTW if fftw_installed() else FftBackend.SCIPY
    if backend is FftBackend.FFTW and not fftw_installed():
        raise ConfigError(
            "tdoa.gcc.fft_backend = 'fftw' needs pyFFTW: pip install 'aural-servo[fftw]' "
            f"(or set it to 'auto' or 'scipy'); importing it failed: {_fftw_import_error()}"
        )
    return backend


class StereoSpectra:
    """Windowed real FFT of one stereo frame.

    window : (n,) float32. ``__call__(frame)`` takes (n, 2) float32 [FS], column 0 =
    microphone 1, and returns (2, n // 2 + 1) complex64, row 0 = microphone 1.
    """

    def __init__(self, window: npt.NDArray[np.float32], backend: FftBackend) -> None:
        n = int(window.size)
        self.window = window
        self.requested = backend
        self.backend = resolve_backend(backend)
        self._plan = None
        if self.backend is FftBackend.FFTW:
            import pyfftw

            self._in = pyfftw.empty_aligned((2, n), dtype="float32")
            self._out = pyfftw.empty_aligned((2, n // 2 + 1), dtype="complex64")
            self._plan = pyfftw.FFTW(self._in, self._out, axes=(1,), flags=_PLANNER, threads=1)
        else:
            self._in = np.zeros((2, n), dtype=np.float32)

    def __reduce__(self) -> tuple[type, tuple[npt.NDArray[np.float32], FftBackend]]:
        # FFTW plans cannot be pickled or copied: a copy makes its own (the same estimated
        # plan); it resolves the backend asked for again, so AUTO unpickles where FFTW is absent
        return (type(self), (self.window, self.requested))

    @property
    def input(self) -> npt.NDArray[np.float32]:
        """(2, n) float32: the windowed frame that ``transform`` reads (write it in place)."""
        return self._in

    def __call__(self, frame: npt.NDArray[np.float32]) -> npt.NDArray[np.complex64]:
        np.multiply(frame.T, self.window, out=self._in)
        return self.transform()

    def transform(self) -> npt.NDArray[np.complex64]:
        """The spectra of ``input`` as it stands (2, n // 2 + 1) complex64."""
        if self._plan is None:
            return scipy.fft.rfft(self._in, axis=1)  # float32 in, complex64 out
        self._plan.execute()
        return self._out


class FftLagCurve:
    """R(tau) = mean over the band's bins of Re(G_k exp(j w_k tau)) on the lag grid
    tau_m = m step, |m| < h, as one zero-padded inverse FFT (FFTW only).

    frame_length N [samples]; step_samples s: the grid step [samples], N / s must be an
    integer M > N (the transform's length); band_start: the FFT bin of the band's first bin;
    n_bins K; half h: the number of lags >= 0. ``__call__(gv)`` takes the weighted
    cross-spectrum (2 K,) float32 interleaved (Re, Im) and returns the curve (2 h - 1,)
    float64, lag -(h - 1) step first (the layout of ``compiled.lag_curve``).
    """

    def __init__(self, frame_length: int, step_samples: float, band_start: int, n_bins: int,
                 half: int) -> None:
        import pyfftw

        why = fft_curve_refusal(frame_length, step_samples, band_start, n_bins, half)
        if why is not None:
            raise ConfigError(f"tdoa.gcc.lag_curve = 'fft': {why}")
        size = fft_curve_length(frame_length, step_samples)
        assert size is not None  # refused above otherwise
        self.size, self._start, self._bins, self._half = size, band_start, n_bins, half
        # FFTW's unnormalised c2r gives 2 sum_k Re(Y_k exp(j 2 pi k m / M)) for 0 < k < M / 2,
        # and w_k tau_m = 2 pi k m / M: R = c2r / (2 K), the factor folded into the input
        self._scale = np.float32(1.0 / (2.0 * n_bins))
        self._in = pyfftw.empty_aligned(size // 2 + 1, dtype="complex64")
        self._out = pyfftw.empty_aligned(size, dtype="float32")
        # pyFFTW preserves the input (no FFTW_DESTROY_INPUT): the zeros outside the band stay,
        # so a hop writes only the band
        self._plan = pyfftw.FFTW(self._in, self._out, direction="FFTW_BACKWARD",
                                 flags=_PLANNER, threads=1)
        self._in[:] = 0.0
        self._args = (frame_length, step_samples, band_start, n_bins, half)

    def __reduce__(self) -> tuple[type, tuple[int, float, int, int, int]]:
        return (type(self), self._args)  # a copy plans again, as StereoSpectra's

    def __call__(self, gv: npt.NDArray[np.float32]) -> FloatArray:
        band = self._in[self._start : self._start + self._bins]
        np.multiply(gv.view(np.complex64), self._scale, out=band)
        self._plan.execute()
        h, out = self._half, self._out
        return np.concatenate((out[self.size - h + 1 :], out[:h])).astype(np.float64)


def fft_curve_refusal(frame_length: int, step_samples: float, band_start: int, n_bins: int,
                      half: int) -> str | None:
    """Why no FFT lag curve can serve this frame, grid, band and lag range, or None."""
    size = fft_curve_length(frame_length, step_samples)
    if size is None:
        return (f"the grid step ({step_samples} sample) must divide the {frame_length}-sample "
                "frame into a longer transform of even length (0.25 or 0.5, not 1)")
    if half > size // 2:
        return f"the lag range ({half} grid steps) exceeds half the {size}-point transform"
    if band_start < 1 or band_start + n_bins > frame_length // 2 + 1:
        return f"the band (bins {band_start}-{band_start + n_bins - 1}) must exclude DC"
    return None


def fft_curve_length(frame_length: int, step_samples: float) -> int | None:
    """The inverse FFT length N / step when it is an integer longer than N, else None."""
    size = frame_length / step_samples
    rounded = round(size)
    if abs(size - rounded) > 1e-9 * size or rounded <= frame_length or rounded % 2:
        return None
    return int(rounded)

"""Signals with known, possibly time-varying, TDOAs for the tracker tests."""

from collections.abc import Callable

import numpy as np
import pytest
from scipy.signal import resample_poly

FS = 16000
UP = 8


def far_field_mix(tau_of_t: list[Callable[[np.ndarray], np.ndarray] | float], n: int,
                  seed: int, snr_db: float = 20.0,
                  colours: list[tuple[float, float]] | None = None) -> np.ndarray:
    """(n, 2) float32 of independent white (or band-passed) sources whose TDOA at sample time
    t [s] is tau_i(t) [s] (mic 2 hears source i tau_i later than mic 1), plus 20 dB noise.

    A constant tau (a float) is applied exactly in the frequency domain; a function of time by
    linear interpolation of the source upsampled x8 (good to ~1 % of tau).
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    out = np.zeros((n, 2))
    for i, tau_fn in enumerate(tau_of_t):
        src = rng.standard_normal(n + 64)
        if colours is not None:
            spec = np.fft.rfft(src)
            f = np.fft.rfftfreq(src.size, 1 / FS)
            lo, hi = colours[i]
            spec[(f < lo) | (f > hi)] = 0.0
            src = np.fft.irfft(spec, src.size)
        if isinstance(tau_fn, float):
            spec = np.fft.rfft(src)
            f = np.fft.rfftfreq(src.size, 1 / FS)
            out[:, 0] += src[32 : 32 + n]
            late = np.fft.irfft(spec * np.exp(-2j * np.pi * f * tau_fn), src.size)
            out[:, 1] += late[32 : 32 + n]
            continue
        fine = resample_poly(src, UP, 1)
        grid = (np.arange(fine.size) / UP - 32) / FS
        tau = tau_fn(t)
        out[:, 0] += np.interp(t + tau / 2, grid, fine)
        out[:, 1] += np.interp(t - tau / 2, grid, fine)
    out += rng.standard_normal(out.shape) * out.std() * 10 ** (-snr_db / 20)
    return (0.1 * out / out.std()).astype(np.float32)


@pytest.fixture
def mix() -> Callable[..., np.ndarray]:
    return far_field_mix

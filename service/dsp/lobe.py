"""The lobe of the PHAT correlation (one white source's correlation), K(x) = mean_k cos(w_k x),
tabulated for CLEAN and the joint refinement; the lag basis and the signature bands of a
front-end's band (``gcc_phat.GccPhat``).

The tables depend only on the band (w_k [rad/s]) and the lag reach [s]; they are computed once
per process for each (band, reach) and shared: callers must not modify them.
"""

from __future__ import annotations

import functools

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
_LOBE_ROWS = 128  # lobe-table rows computed at once (~1 MB of phases)


def lobe_tables(omega: FloatArray, reach: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Lobe tables on 4097 lags x in [-2.2 reach, 2.2 reach] [s]: x, K(x) = mean_k cos(w_k x)
    and K'(x), shared by every front-end with the same band and reach (do not modify them)."""
    return _lobe_tables_cached(omega.tobytes(), float(reach))


@functools.lru_cache(maxsize=8)
def _lobe_tables_cached(omega_bytes: bytes, reach: float) -> tuple[FloatArray, ...]:
    omega = np.frombuffer(omega_bytes, dtype=np.float64)
    kx = np.linspace(-2.2 * reach, 2.2 * reach, 4097)
    kv, kd = np.empty(kx.size), np.empty(kx.size)
    for a in range(0, kx.size, _LOBE_ROWS):  # row blocks: same values, a cache-sized buffer
        b = min(a + _LOBE_ROWS, kx.size)
        kph = np.outer(kx[a:b], omega)
        kv[a:b] = np.cos(kph).mean(axis=1)
        np.sin(kph, out=kph)
        kph *= omega
        kd[a:b] = -kph.mean(axis=1)
    return kx, kv, kd  # left writeable: np.interp copies read-only tables on every call


def lag_basis(lags: FloatArray, omega: FloatArray) -> npt.NDArray[np.float32]:
    """Float32 basis (n_lags, 2 n_bins), interleaved (cos, -sin) per bin and divided by n_bins,
    that maps the weighted cross-spectrum viewed as (Re, Im) pairs to
    R(tau) = mean_k Re(G_k exp(j w_k tau)) on ``lags`` [s]."""
    phase = np.outer(lags, omega)
    out = np.empty((lags.size, 2 * omega.size))
    out[:, 0::2], out[:, 1::2] = np.cos(phase), -np.sin(phase)
    return (out / omega.size).astype(np.float32)


def band_starts(n_bins: int, n_bands: int) -> npt.NDArray[np.intp]:
    """Start index of each of ``n_bands`` near-equal contiguous groups of ``n_bins`` bins."""
    n_bands = max(1, min(n_bands, n_bins))
    return np.unique(np.linspace(0, n_bins, n_bands + 1).astype(np.intp)[:-1])

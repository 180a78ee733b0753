"""Kernel of the PHAT correlation, K(x) = mean_k cos(w_k x), tabulated for the joint refinement.

The tables depend only on the band (w_k [rad/s]) and the lag reach [s]; they are computed once
per process for each (band, reach) and shared: callers must not modify them.
"""

from __future__ import annotations

import functools

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
_KERNEL_ROWS = 128  # kernel-table rows computed at once (~1 MB of phases)


def kernel_tables(omega: FloatArray, reach: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Kernel tables on 4097 lags x in [-2.2 reach, 2.2 reach] [s]: x, K(x) = mean_k cos(w_k x)
    and K'(x), shared by every front-end with the same band and reach (do not modify them)."""
    return _kernel_tables_cached(omega.tobytes(), float(reach))


@functools.lru_cache(maxsize=8)
def _kernel_tables_cached(omega_bytes: bytes, reach: float) -> tuple[FloatArray, ...]:
    omega = np.frombuffer(omega_bytes, dtype=np.float64)
    kx = np.linspace(-2.2 * reach, 2.2 * reach, 4097)
    kv, kd = np.empty(kx.size), np.empty(kx.size)
    for a in range(0, kx.size, _KERNEL_ROWS):  # row blocks: same values, a cache-sized buffer
        b = min(a + _KERNEL_ROWS, kx.size)
        kph = np.outer(kx[a:b], omega)
        kv[a:b] = np.cos(kph).mean(axis=1)
        np.sin(kph, out=kph)
        kph *= omega
        kd[a:b] = -kph.mean(axis=1)
    return kx, kv, kd  # left writeable: np.interp copies read-only tables on every call

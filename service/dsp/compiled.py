"""The per-hop loops of the front-end, compiled with numba.

Each of them ran as a dozen small numpy calls per hop (CLEAN's passes over the lag grid, the
Newton step and band coherence of each peak, the checks of a hop's samples), and a hop costs
what those calls cost to dispatch, not what they compute. Compiled, each is one call and one
pass over its data. They take plain arrays and numbers, so the callers in ``peaks`` and
``gcc_phat`` keep their signatures. Compiled once per machine (``cache=True`` keeps the machine
code next to this file, or in ``NUMBA_CACHE_DIR``); ``warm_up()`` compiles them before a
real-time loop starts.
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@numba.njit(cache=True, nogil=True)
def _kernel_at(x: float, x0: float, per: float, kv: FloatArray) -> float:
    """K(x) by linear interpolation of the uniform table kv on x0 + i / per (ends held)."""
    last = kv.size - 1
    pos = (x - x0) * per
    if pos <= 0.0:
        return kv[0]
    if pos >= last:
        return kv[last]
    i = int(pos)
    return kv[i] + (pos - i) * (kv[i + 1] - kv[i])


@numba.njit(cache=True, nogil=True)
def _highest_free_maximum(res: FloatArray, free: npt.NDArray[np.bool_]) -> int:
    """Index of the first of the highest interior local maxima not blocked, or -1."""
    best, top = -1, -np.inf
    for i in range(1, res.size - 1):
        v = res[i]
        if free[i] and v > res[i - 1] and v >= res[i + 1] and v > top:
            best, top = i, v
    return best


@numba.njit(cache=True, nogil=True)
def _remove_peak(res: FloatArray, j: int, grid_kernel: FloatArray, kx: FloatArray,
                 kv: FloatArray, step: float, min_height: float) -> None:
    """Subtract peak j's kernel: at its parabola-refined lag and height when it is at least
    ``min_height`` high with a curved top, else its height times K at the grid point."""
    n = res.size
    a, b, c = res[j - 1], res[j], res[j + 1]
    denom = a - 2.0 * b + c
    if b >= min_height and denom < 0.0:
        delta = min(max(0.5 * (a - c) / denom, -0.5), 0.5)
        top = b - 0.25 * (a - c) * delta
        x0, per = kx[0], (kx.size - 1) / (kx[-1] - kx[0])
        for i in range(n):
            res[i] -= top * _kernel_at((i - (j + delta)) * step, x0, per, kv)
    else:
        centre = n - 1
        for i in range(n):
            res[i] -= b * grid_kernel[centre - j + i]


@numba.njit(cache=True, nogil=True)
def clean_pick(curve: FloatArray, grid_kernel: FloatArray, max_peaks: int, min_relative: float,
               block_reach: int, kx: FloatArray, kv: FloatArray, step: float,
               min_height: float) -> npt.NDArray[np.intp]:
    """CLEAN on the lag grid (``peaks.pick_clean``): grid indices (k,), highest first."""
    res = curve.copy()
    free = np.ones(res.size, dtype=np.bool_)
    kept = np.empty(max_peaks, dtype=np.intp)
    k, floor = 0, -np.inf
    while k < max_peaks:
        j = _highest_free_maximum(res, free)
        if j < 0:
            break
        if k == 0:
            floor = min_relative * res[j]
        elif res[j] < floor:
            break
        kept[k] = j
        k += 1
        _remove_peak(res, j, grid_kernel, kx, kv, step, min_height)
        free[max(0, j - block_reach) : min(res.size, j + block_reach + 1)] = False
    return kept[:k]


@numba.njit(cache=True, nogil=True, fastmath=True)
def newton_and_bands(idx: npt.NDArray[np.intp], basis: npt.NDArray[np.float32],
                     gv: npt.NDArray[np.float32], omega: FloatArray,
                     band_of: npt.NDArray[np.intp], band_scale: FloatArray,
                     with_bands: bool) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per peak p at grid index idx[p]: R' and R'' of the continuous correlation there, and
    its correlation restricted to each band (``gcc_phat.GccPhat._refine``), in one pass.

    basis (n_lags, 2 n) interleaved (cos, -sin) / n; gv (2 n,) interleaved (Re, Im) of the
    weighted cross-spectrum; omega (n,) [rad/s]; band_of (n,) the band of each bin;
    band_scale (n_bands,) n / bins in the band. Returns slope (k,), bend (k,), bands
    (k, n_bands) (zeros unless ``with_bands``).
    """
    k, n = idx.size, omega.size
    slope, bend = np.zeros(k), np.zeros(k)
    bands = np.zeros((k, band_scale.size))
    for p in range(k):
        row = basis[idx[p]]
        d1 = 0.0
        d2 = 0.0
        for m in range(n):
            c, s = float(row[2 * m]), float(row[2 * m + 1])  # cos / n, -sin / n
            gr, gi, w = float(gv[2 * m]), float(gv[2 * m + 1]), omega[m]
            corr = c * gr + s * gi  # this bin's term of R at the grid lag
            d1 += w * (s * gr - c * gi)
            d2 -= w * w * corr
            if with_bands:
                bands[p, band_of[m]] += corr
        slope[p], bend[p] = d1, d2
        if with_bands:
            bands[p] *= band_scale
    return slope, bend, bands


@numba.njit(cache=True, nogil=True)
def phat_average(spec: npt.NDArray[np.complex64], start: int, avg: npt.NDArray[np.complex64],
                 auto: npt.NDArray[np.float32], lam: float, first: bool, epsilon: float,
                 gv: npt.NDArray[np.float32]) -> None:
    """Recursive averaging and PHAT weighting of one hop (``GccPhat.process_spectra``).

    spec (2, bins) the microphones' spectra, of which bins start ... start + n are the band;
    avg (n,) <X2 X1*> and auto (n,) <|X1||X2|>, updated in place with forgetting ``lam``
    (``first``: set to this hop's); gv (2 n,) receives avg / (auto + floor) interleaved
    (Re, Im), the floor being ``epsilon`` times the mean of auto.
    """
    n = avg.size
    total = 0.0
    for m in range(n):
        cross = spec[1, start + m] * np.conj(spec[0, start + m])
        if first:  # not 0 x the old value: the arrays may hold anything
            avg[m] = cross
            auto[m] = abs(cross)
        else:
            avg[m] = lam * avg[m] + (1.0 - lam) * cross
            auto[m] = lam * auto[m] + (1.0 - lam) * abs(cross)
        total += auto[m]
    floor = epsilon * total / n + 1e-30
    for m in range(n):
        scale = 1.0 / (auto[m] + floor)
        gv[2 * m] = avg[m].real * scale
        gv[2 * m + 1] = avg[m].imag * scale


@numba.njit(cache=True, nogil=True)
def segment_stats(chans: npt.NDArray[np.float32], clip_level: float) -> tuple[bool, FloatArray,
                                                                              int]:
    """One pass over channel-major samples (2, n): (all finite, per-channel variance (2,) of
    the samples less their first one, samples with |x| >= clip_level)."""
    n = chans.shape[1]
    var = np.zeros(chans.shape[0])
    clipped = 0
    for ch in range(chans.shape[0]):
        first = float(chans[ch, 0])
        total = 0.0
        square = 0.0
        for i in range(n):
            x = float(chans[ch, i])
            if not np.isfinite(x):
                return False, var, 0
            d = x - first  # removes a DC offset exactly before squaring
            total += d
            square += d * d
            if abs(x) >= clip_level:
                clipped += 1
        mean = total / n
        var[ch] = square / n - mean * mean
    return True, var, clipped


def warm_up() -> None:
    """Compile (or load from the cache) every kernel, on tiny inputs."""
    curve = np.array([0.0, 1.0, 0.2, 0.5, 0.0])
    table = np.linspace(-1.0, 1.0, 9)
    clean_pick(curve, np.zeros(9), 2, 0.05, 1, table, np.cos(table), 0.1, 0.3)
    basis = np.zeros((5, 4), dtype=np.float32)
    newton_and_bands(np.array([1], dtype=np.intp), basis, np.zeros(4, dtype=np.float32),
                     np.ones(2), np.zeros(2, dtype=np.intp), np.ones(1), True)
    segment_stats(np.zeros((2, 4), dtype=np.float32), 0.99)
    for dtype in (np.complex64, np.complex128):  # the tracker's spectra, and GccPhat.process's
        phat_average(np.ones((2, 3), dtype=dtype), 1, np.zeros(2, dtype=np.complex64),
                     np.zeros(2, dtype=np.float32), 0.9, True, 1e-3, np.zeros(4, dtype=np.float32))

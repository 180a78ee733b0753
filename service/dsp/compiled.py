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
def _lobe_at(x: float, x0: float, per: float, kv: FloatArray) -> float:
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
def _remove_peak(res: FloatArray, j: int, grid_lobe: FloatArray, kx: FloatArray,
                 kv: FloatArray, step: float, min_height: float) -> None:
    """Subtract peak j's lobe: at its parabola-refined lag and height when it is at least
    ``min_height`` high with a curved top, else its height times K at the grid point."""
    n = res.size
    a, b, c = res[j - 1], res[j], res[j + 1]
    denom = a - 2.0 * b + c
    if b >= min_height and denom < 0.0:
        delta = min(max(0.5 * (a - c) / denom, -0.5), 0.5)
        top = b - 0.25 * (a - c) * delta
        x0, per = kx[0], (kx.size - 1) / (kx[-1] - kx[0])
        for i in range(n):
            res[i] -= top * _lobe_at((i - (j + delta)) * step, x0, per, kv)
    else:
        centre = n - 1
        for i in range(n):
            res[i] -= b * grid_lobe[centre - j + i]


@numba.njit(cache=True, nogil=True)
def clean_pick(curve: FloatArray, grid_lobe: FloatArray, max_peaks: int, min_relative: float,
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
        _remove_peak(res, j, grid_lobe, kx, kv, step, min_height)
        free[max(0, j - block_reach) : min(res.size, j + block_reach + 1)] = False
    return kept[:k]


@numba.njit(cache=True, nogil=True, fastmath=True)
def lag_curve(half_basis: npt.NDArray[np.float32],
              gv: npt.NDArray[np.float32]) -> FloatArray:
    """R on the whole symmetric lag grid (2 h - 1,) from the basis rows of the lags >= 0
    (h, 2 n) and the weighted cross-spectrum gv (2 n,) interleaved (Re, Im).

    A row is (cos, -sin)(w tau) / n; at -tau the sines change sign, so with E and O the sums
    over the cosine and sine columns R(tau) = E + O and R(-tau) = E - O: half the basis read
    per hop for the same products (float32 sums, as BLAS's).
    """
    h, n2 = half_basis.shape
    curve = np.empty(2 * h - 1)
    for r in range(h):
        row = half_basis[r]
        even = np.float32(0.0)
        odd = np.float32(0.0)
        for m in range(n2 // 2):
            even += row[2 * m] * gv[2 * m]
            odd += row[2 * m + 1] * gv[2 * m + 1]
        curve[h - 1 + r] = even + odd
        curve[h - 1 - r] = even - odd
    return curve


@numba.njit(cache=True, nogil=True, fastmath=True)
def newton_and_bands(idx: npt.NDArray[np.intp], half_basis: npt.NDArray[np.float32],
                     gv: npt.NDArray[np.float32], omega: FloatArray,
                     band_starts: npt.NDArray[np.intp], band_scale: FloatArray,
                     with_bands: bool) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per peak p at grid index idx[p] of the symmetric lag grid (``lag_curve``): R' and R''
    of the continuous correlation there, and its correlation restricted to each band
    (``gcc_phat.GccPhat._refine``), in one pass.

    half_basis (h, 2 n) interleaved (cos, -sin) / n of the lags >= 0 (grid index h - 1 is
    lag 0); gv (2 n,) interleaved (Re, Im) of the weighted cross-spectrum; omega (n,)
    [rad/s]; band_starts (n_bands,) the first bin of each (contiguous) band; band_scale
    (n_bands,) n / bins in the band. Returns slope (k,), bend (k,), bands (k, n_bands)
    (zeros unless ``with_bands``).

    R' and R'' are the row's dot products with the cross-spectrum weighted by j w and -w^2
    (built once per call) and a band's correlation its dot product with the cross-spectrum
    over the band's bins: unit-stride float32 sums that the compiler vectorises (relative
    error ~1e-7, the float32 of the data). A negative lag reads the row of its opposite with
    the conjugate cross-spectrum: R, R'' and the bands are those, R' changes sign.
    """
    k, n, n_bands = idx.size, omega.size, band_scale.size
    zero = half_basis.shape[0] - 1
    gvs = np.empty((2, 2 * n), dtype=np.float32)  # gv and its conjugate
    w1s, w2s = np.empty((2, 2 * n), dtype=np.float32), np.empty((2, 2 * n), dtype=np.float32)
    for c in range(2):
        sign = np.float32(1.0 - 2.0 * c)
        for m in range(n):
            gr, gi, w = gv[2 * m], sign * gv[2 * m + 1], np.float32(omega[m])
            gvs[c, 2 * m], gvs[c, 2 * m + 1] = gr, gi
            w1s[c, 2 * m], w1s[c, 2 * m + 1] = -w * gi, w * gr
            w2s[c, 2 * m], w2s[c, 2 * m + 1] = -w * w * gr, -w * w * gi
    slope, bend = np.zeros(k), np.zeros(k)
    bands = np.zeros((k, n_bands))
    for p in range(k):
        c = 1 if idx[p] < zero else 0
        row, g = half_basis[abs(idx[p] - zero)], gvs[c]
        w1, w2 = w1s[c], w2s[c]
        d1 = np.float32(0.0)
        d2 = np.float32(0.0)
        for j in range(2 * n):
            d1 += row[j] * w1[j]
            d2 += row[j] * w2[j]
        slope[p], bend[p] = -d1 if c else d1, d2
        if not with_bands:
            continue
        for b in range(n_bands):
            start = 2 * band_starts[b]
            count = (2 * band_starts[b + 1] if b + 1 < n_bands else 2 * n) - start
            part, gb = row[start : start + count], g[start : start + count]
            corr = np.float32(0.0)
            for j in range(count):  # a loop from 0 over slices: the form that vectorises
                corr += part[j] * gb[j]
            bands[p, b] = corr * band_scale[b]
    return slope, bend, bands


@numba.njit(cache=True, nogil=True)
def refine_peaks(idx: npt.NDArray[np.intp], curve: FloatArray,
                 half_basis: npt.NDArray[np.float32],
                 gv: npt.NDArray[np.float32], omega: FloatArray,
                 band_starts: npt.NDArray[np.intp],
                 band_scale: FloatArray, lags: FloatArray, reach: float, newton: bool,
                 with_bands: bool) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Sub-sample lags (k,) [s], heights (k,) and band coherence (k, n_bands) of the peaks at
    grid indices idx of ``curve`` (``gcc_phat.GccPhat._refine``), highest first (stable);
    half_basis as in ``newton_and_bands``, lags (2 h - 1,) [s] the grid.

    newton (PHAT): one Newton step from the grid point on the exact continuous correlation,
    at most one grid step, the height corrected to second order; else a parabola through the
    grid neighbours (at most half a step) and the grid height. Lags clamped to +-reach.
    """
    slope, bend, bands = newton_and_bands(idx, half_basis, gv, omega, band_starts, band_scale,
                                          with_bands)
    k, step = idx.size, lags[1] - lags[0]
    taus, heights = np.empty(k), np.empty(k)
    for p in range(k):
        j, h = idx[p], curve[idx[p]]
        if newton:
            d1, d2 = slope[p], bend[p]
            delta = min(max(-d1 / d2 if d2 < 0 else 0.0, -step), step)
            h = h + d1 * delta + 0.5 * d2 * delta * delta
        else:
            delta = 0.0
            if 0 < j < curve.size - 1:
                a, c = curve[j - 1], curve[j + 1]
                denom = a - 2.0 * h + c
                if denom < 0:
                    delta = min(max(0.5 * (a - c) / denom, -0.5), 0.5) * step
        taus[p], heights[p] = min(max(lags[j] + delta, -reach), reach), h
    order = np.arange(k)
    for p in range(1, k):  # insertion sort, highest first; equal heights keep their order
        q = p
        while q > 0 and heights[order[q - 1]] < heights[order[q]]:
            order[q - 1], order[q] = order[q], order[q - 1]
            q -= 1
    return taus[order], heights[order], bands[order]


@numba.njit(cache=True, nogil=True, fastmath=True)
def phat_average(spec: npt.NDArray[np.complex64], start: int, avg: npt.NDArray[np.complex64],
                 auto: npt.NDArray[np.float32], lam: float, first: bool, epsilon: float,
                 gv: npt.NDArray[np.float32]) -> None:
    """Recursive averaging and PHAT weighting of one hop (``GccPhat.process_spectra``).

    spec (2, bins) the microphones' spectra, of which bins start ... start + n are the band;
    avg (n,) <X2 X1*> and auto (n,) <|X1||X2|>, updated in place with forgetting ``lam``
    (``first``: set to this hop's); gv (2 n,) receives avg / (auto + floor) interleaved
    (Re, Im), the floor being ``epsilon`` times the mean of auto.

    Float32 throughout, as the spectra (a float64 forgetting factor made every product
    complex128: 32 us per hop at 48 kHz, 12 us this way; relative change ~4e-7). The spectra
    must be finite and below ~1e18: with fastmath a NaN makes the division raise, and a square
    that overflows would leave an infinite average that never decays. The callers judge every
    sample first (``check_frame``: NaN / Inf, and a channel far beyond full scale). NumPy's
    error model or a guard in the loop would change how LLVM vectorises the sums, and so
    every result's rounding.
    """
    n = avg.size
    keep, new = np.float32(lam), np.float32(1.0 - lam)
    total = np.float32(0.0)
    for m in range(n):
        a, b = spec[0, start + m], spec[1, start + m]
        cr = np.float32(b.real * a.real + b.imag * a.imag)  # X2 conj(X1)
        ci = np.float32(b.imag * a.real - b.real * a.imag)
        mag = np.sqrt(cr * cr + ci * ci)
        if not first:  # first: not 0 x the old value, the arrays may hold anything
            cr = keep * avg[m].real + new * cr
            ci = keep * avg[m].imag + new * ci
            mag = keep * auto[m] + new * mag
        avg[m] = complex(cr, ci)
        auto[m] = mag
        total += mag
    floor = np.float32(epsilon) * total / np.float32(n) + np.float32(1e-30)
    for m in range(n):
        scale = np.float32(1.0) / (auto[m] + floor)
        gv[2 * m] = avg[m].real * scale
        gv[2 * m + 1] = avg[m].imag * scale


@numba.njit(cache=True, nogil=True)
def _solve_amplitudes(m: FloatArray, b: FloatArray) -> tuple[bool, FloatArray]:
    """(solved, x) with m x = b (k, k), by Gaussian elimination with partial pivoting;
    not solved when |det m| < 1e-12 (m has a unit diagonal: nearly merged lobes)."""
    k = b.size
    a, x = m.copy(), b.copy()
    det = 1.0
    for c in range(k):
        p = c + np.argmax(np.abs(a[c:, c]))
        if p != c:
            for j in range(k):
                a[c, j], a[p, j] = a[p, j], a[c, j]
            x[c], x[p] = x[p], x[c]
            det = -det
        det *= a[c, c]
        if a[c, c] == 0.0:
            return False, x
        for r in range(c + 1, k):
            f = a[r, c] / a[c, c]
            for j in range(c, k):
                a[r, j] -= f * a[c, j]
            x[r] -= f * x[c]
    if abs(det) < 1e-12:
        return False, x
    for c in range(k - 1, -1, -1):
        total = x[c]
        for j in range(c + 1, k):
            total -= a[c, j] * x[j]
        x[c] = total / a[c, c]
    return True, x


@numba.njit(cache=True, nogil=True)
def joint_refine(taus: FloatArray, heights: FloatArray, x0: float, per: float, kv: FloatArray,
                 kd: FloatArray, k2: float, reach: float, cap: float, sample_rate: float,
                 min_gap_samples: float, passes: int) -> tuple[FloatArray, FloatArray]:
    """Refined lags (k,) [s] and amplitudes (k,) of peaks known to be sources
    (``joint.JointRefiner.refine``): ``passes`` rounds of solving K(t_p - est_q) a = heights
    and moving each peak by the pull of the others' lobes, at most ``cap`` [s]. Unchanged
    when fewer than two peaks, two nearer than ``min_gap_samples``, a singular system or an
    amplitude that is not positive. Lobe tables kv, kd on x0 + i / per [s]."""
    k = taus.size
    if k < 2:
        return taus, heights
    for p in range(k):
        for q in range(p + 1, k):
            if abs(taus[p] - taus[q]) * sample_rate < min_gap_samples:
                return taus, heights
    est, amp = taus.copy(), heights
    m, slope = np.empty((k, k)), np.empty((k, k))
    for _ in range(passes):
        for p in range(k):
            for q in range(k):
                m[p, q] = _lobe_at(taus[p] - est[q], x0, per, kv)
                slope[p, q] = _lobe_at(taus[p] - est[q], x0, per, kd)
        solved, amp = _solve_amplitudes(m, heights)
        if not solved or amp.min() <= 0.0:
            return taus, heights
        new = np.empty(k)
        for p in range(k):
            pull = 0.0
            for q in range(k):
                if q != p:
                    pull += slope[p, q] * amp[q]
            new[p] = taus[p] + min(max(pull / (amp[p] * k2), -cap), cap)
        est = new
    for p in range(k):
        est[p] = min(max(est[p], -reach), reach)
    return est, amp


@numba.njit(cache=True, nogil=True)
def window_ring(data: npt.NDArray[np.float32], end: int, window: npt.NDArray[np.float32],
                out: npt.NDArray[np.float32]) -> None:
    """out (2, n) = the n frames of the ring ``data`` (capacity, 2) that end just before row
    ``end`` (taken modulo the capacity, wrapping), channel-major, times ``window`` (n,): the
    FFT's input read straight from the ring (``RingBuffer.window_latest``), the same float32
    products as ``np.multiply(frame.T, window)`` on a copied frame."""
    cap, n = data.shape[0], window.size
    start = (end - n) % cap
    first = min(n, cap - start)  # frames before the wrap: two loops, no test per frame
    _window_rows(data[start : start + first], window, out, np.intp(0))  # not a literal 0
    _window_rows(data[: n - first], window, out, first)


@numba.njit(cache=True, nogil=True)
def _window_rows(rows: npt.NDArray[np.float32], window: npt.NDArray[np.float32],
                 out: npt.NDArray[np.float32], at: int) -> None:
    """out[:, at + i] = rows[i] * window[at + i] for the contiguous ring rows (m, 2)."""
    for i in range(rows.shape[0]):
        w = window[at + i]
        out[0, at + i] = rows[i, 0] * w
        out[1, at + i] = rows[i, 1] * w


def warm_up() -> None:
    """Compile (or load from the cache) every compiled function of the front-end, on tiny inputs."""
    curve = np.array([0.0, 1.0, 0.2, 0.5, 0.0])
    table = np.linspace(-1.0, 1.0, 9)
    clean_pick(curve, np.zeros(9), 2, 0.05, 1, table, np.cos(table), 0.1, 0.3)
    basis = np.zeros((3, 4), dtype=np.float32)
    lag_curve(basis, np.zeros(4, dtype=np.float32))
    for newton in (True, False):
        refine_peaks(np.array([1, 3], dtype=np.intp), curve, basis, np.zeros(4, np.float32),
                     np.ones(2), np.zeros(1, dtype=np.intp), np.ones(1), table[:5], 1.0,
                     newton, True)
    window_ring(np.zeros((4, 2), dtype=np.float32), 1, np.ones(3, dtype=np.float32),
                np.zeros((2, 3), dtype=np.float32))
    joint_refine(np.array([-1e-4, 0.0, 2e-4]), np.array([0.5, 0.3, 0.2]), table[0], 4.0,
                 np.cos(table), -np.sin(table), -1.0, 1.0, 1e-5, 16000.0, 1.5, 2)
    for dtype in (np.complex64, np.complex128):  # the tracker's spectra, and GccPhat.process's
        phat_average(np.ones((2, 3), dtype=dtype), 1, np.zeros(2, dtype=np.complex64),
                     np.zeros(2, dtype=np.float32), 0.9, True, 1e-3, np.zeros(4, dtype=np.float32))

"""Peak picking on the GCC lag grid: plain local maxima, or CLEAN (sidelobes removed).

``curve`` is the correlation R (n_lags,) on a uniform lag grid; both pickers return grid
indices (k,) highest first, k <= ``max_peaks``; the caller refines lags and heights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def pick_maxima(
    curve: FloatArray, max_peaks: int, min_relative: float, min_sep: float, block_reach: int
) -> npt.NDArray[np.intp]:
    """Local maxima at least ``min_relative`` of the highest, highest first; a kept maximum
    blocks ``block_reach`` grid points on each side when ``min_sep`` [grid steps] > 2."""
    mid = curve[1:-1]
    cand_arr = np.flatnonzero((mid > curve[:-2]) & (mid >= curve[2:]))
    if cand_arr.size == 0:
        return cand_arr
    values = mid[cand_arr].tolist()  # a few dozen maxima at most: plain Python from here
    # stable, highest first (reverse=True keeps equal keys in their original order)
    order = sorted(range(len(values)), key=values.__getitem__, reverse=True)
    floor = min_relative * values[order[0]]
    where = cand_arr.tolist()
    cand = [where[j] + 1 for j in order if values[j] >= floor]
    if min_sep <= 2.0:  # distinct grid maxima are always >= 2 steps apart
        return np.array(cand[:max_peaks], dtype=np.intp)
    kept: list[int] = []
    blocked: set[int] = set()
    for i in cand[: 4 * max_peaks]:
        if i in blocked:
            continue
        kept.append(i)
        if len(kept) == max_peaks:
            break
        blocked.update(range(i - block_reach, i + block_reach + 1))
    return np.array(kept, dtype=np.intp)


@dataclass(frozen=True)
class SubGridKernel:
    """The kernel K on a fine table (kx [s], kv), the lag-grid step [s], and the height from
    which CLEAN removes a peak at its parabola-refined lag and height instead of its grid
    point: a loud peak off the grid otherwise leaves ~7 % of itself beside it, enough to hide
    a source 50 times weaker."""

    kx: FloatArray
    kv: FloatArray
    step_s: float
    min_height: float

    def component(self, residual: FloatArray, j: int) -> FloatArray | None:
        """height x K(lag - refined lag) over the grid, or None (edge, flat top, low peak)."""
        if j < 1 or j > residual.size - 2:
            return None
        a, b, c = (float(v) for v in residual[j - 1 : j + 2])
        denom = a - 2.0 * b + c
        if b < self.min_height or denom >= 0.0:
            return None
        delta = min(max(0.5 * (a - c) / denom, -0.5), 0.5)
        top = b - 0.25 * (a - c) * delta
        x = (np.arange(residual.size) - (j + delta)) * self.step_s
        return top * np.interp(x, self.kx, self.kv)


def pick_clean(
    curve: FloatArray, grid_kernel: FloatArray, max_peaks: int, min_relative: float,
    block_reach: int, subgrid: SubGridKernel | None = None,
) -> npt.NDArray[np.intp]:
    """CLEAN: take the highest local maximum, subtract its height times the kernel
    K(lag - lag_peak) from the curve, repeat. A loud source's sidelobes (up to ~0.12 of its
    height) go with it, and a weak source beside it stays visible. Peaks at least
    ``subgrid.min_height`` high are removed at their refined lag (``SubGridKernel``).

    grid_kernel : (2 n_lags - 1,) K(m step) for m = -(n_lags - 1) ... n_lags - 1.
    """
    n = curve.size
    residual, centre = curve.copy(), n - 1
    # views of the residual, updated in place: one comparison per side per pass
    mid, left, right = residual[1:-1], residual[:-2], residual[2:]
    free = np.ones(n - 2, dtype=bool)  # interior points not blocked by a kept peak
    is_max, higher = np.empty(n - 2, dtype=bool), np.empty(n - 2, dtype=bool)
    kept: list[int] = []
    floor = -np.inf
    while len(kept) < max_peaks:
        np.greater(mid, left, out=is_max)
        is_max &= np.greater_equal(mid, right, out=higher)
        is_max &= free
        best = int(np.where(is_max, mid, -np.inf).argmax())  # first of the highest, as before
        if not is_max[best]:
            break
        j = best + 1
        height = float(residual[j])
        if not kept:
            floor = min_relative * height
        elif height < floor:
            break
        kept.append(j)
        fine = subgrid.component(residual, j) if subgrid is not None else None
        if fine is not None:
            residual -= fine
        else:
            residual -= height * grid_kernel[centre - j : centre - j + n]
        free[max(0, j - block_reach - 1) : j + block_reach] = False
    return np.array(kept, dtype=np.intp)

"""Peak picking on the GCC lag grid: plain local maxima, or CLEAN (sidelobes removed).

``curve`` is the correlation R (n_lags,) on a uniform lag grid; both pickers return grid
indices (k,) highest first, k <= ``max_peaks``; the caller refines lags and heights.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from service.dsp.compiled import clean_pick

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
class SubGridLobe:
    """The lobe K on a fine table (kx [s], kv), the lag-grid step [s], and the height from
    which CLEAN removes a peak at its parabola-refined lag and height instead of its grid
    point: a loud peak off the grid otherwise leaves ~7 % of itself beside it, enough to hide
    a source 50 times weaker."""

    kx: FloatArray
    kv: FloatArray
    step_s: float
    min_height: float


_NO_SUBGRID = SubGridLobe(np.array([-1.0, 1.0]), np.zeros(2), 1.0, np.inf)


def pick_clean(
    curve: FloatArray, grid_lobe: FloatArray, max_peaks: int, min_relative: float,
    block_reach: int, subgrid: SubGridLobe | None = None,
) -> npt.NDArray[np.intp]:
    """CLEAN: take the highest local maximum, subtract its height times the lobe
    K(lag - lag_peak) from the curve, repeat. A loud source's sidelobes (up to ~0.12 of its
    height) go with it, and a weak source beside it stays visible. Peaks at least
    ``subgrid.min_height`` high are removed at their refined lag (``SubGridLobe``).
    Compiled (``compiled.clean_pick``): the passes over the grid are its whole cost.

    grid_lobe : (2 n_lags - 1,) K(m step) for m = -(n_lags - 1) ... n_lags - 1.
    """
    sub = subgrid if subgrid is not None else _NO_SUBGRID
    return clean_pick(np.ascontiguousarray(curve, dtype=np.float64), grid_lobe, max_peaks,
                      min_relative, block_reach, sub.kx, sub.kv, sub.step_s, sub.min_height)


class PeakTables(NamedTuple):
    """What CLEAN (``pick_clean``) and the Newton refinement (``compiled.refine_peaks``) of one
    PHAT front-end read, as one argument of compiled callers (``GccPhat.peak_tables``).

    grid_lobe (2 L - 1,) K(m step); max_peaks; min_relative; block_reach [grid steps];
    kx [s], kv (m,) the fine lobe table and step_s [s], min_height: ``SubGridLobe``;
    half_basis (h, 2 n) float32 the lag basis of the lags >= 0; omega (n,) [rad/s];
    band_starts (n_bands,), band_scale (n_bands,): the signature bands; lags (L,) [s] the grid;
    reach [s] the refined lags' bound.
    """

    grid_lobe: FloatArray
    max_peaks: int
    min_relative: float
    block_reach: int
    kx: FloatArray
    kv: FloatArray
    step_s: float
    min_height: float
    half_basis: npt.NDArray[np.float32]
    omega: FloatArray
    band_starts: npt.NDArray[np.intp]
    band_scale: FloatArray
    lags: FloatArray
    reach: float

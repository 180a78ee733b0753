"""The compiled per-hop loops agree with the numpy expressions they replace."""

from __future__ import annotations

import numpy as np
import pytest

from service.dsp.compiled import (
    lag_curve,
    newton_and_bands,
    phat_average,
    refine_peaks,
)
from service.dsp.ring_check import segment_stats as ring_segment_stats


def segment_stats(chans: np.ndarray, clip_level: float) -> tuple[bool, list[float], int]:
    """The frame check's statistics of channel-major samples (2, n), as a ring of n frames."""
    rows = np.ascontiguousarray(chans.T)
    finite, var0, var1, clipped = ring_segment_stats(rows, 0, rows.shape[0], clip_level)
    return finite, np.array([var0, var1]), clipped


def test_segment_stats_matches_numpy_and_sees_a_last_bad_sample() -> None:
    rng = np.random.default_rng(0)
    chans = (0.1 * rng.standard_normal((2, 512)) + [[0.2], [-0.1]]).astype(np.float32)
    chans[1, 7] = 0.995
    finite, var, clipped = segment_stats(chans, 0.99)
    assert finite
    assert var == pytest.approx(chans.astype(np.float64).var(axis=1), rel=1e-6)
    assert clipped == 1
    for bad in (np.nan, np.inf, -np.inf):
        broken = chans.copy()
        broken[1, -1] = bad
        assert not segment_stats(broken, 0.99)[0]
    dc = np.full((2, 512), 0.25, dtype=np.float32)
    assert segment_stats(dc, 0.99)[1].tolist() == [0.0, 0.0]  # DC is exactly zero variance


def _half_basis(lags: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """(cos, -sin)(w tau) / n of the lags >= 0, interleaved per bin, float32."""
    phase = np.outer(lags[lags.size // 2 :], omega)
    out = np.empty((phase.shape[0], 2 * omega.size))
    out[:, 0::2], out[:, 1::2] = np.cos(phase), -np.sin(phase)
    return (out / omega.size).astype(np.float32)


def test_curve_and_newton_terms_match_the_continuous_correlation() -> None:
    rng = np.random.default_rng(1)
    n = 40
    omega = np.linspace(100.0, 20000.0, n)
    lags = np.arange(-6, 7) * 2e-5  # symmetric grid, index 6 is lag 0
    basis = _half_basis(lags, omega)
    gv = rng.standard_normal(2 * n).astype(np.float32)
    g = gv.astype(np.float64)[0::2] + 1j * gv.astype(np.float64)[1::2]
    phase = np.exp(1j * np.outer(lags, omega))
    assert lag_curve(basis, gv) == pytest.approx((phase @ g).real / n, abs=1e-6)
    edges = np.array([0, 10, 25], dtype=np.intp)
    counts = np.diff(np.append(edges, n))
    idx = np.array([1, 6, 11], dtype=np.intp)  # a negative lag, zero, a positive lag
    slope, bend, bands = newton_and_bands(idx, basis, gv, omega, edges, n / counts, True)
    terms = phase[idx] * g / n  # the bins' terms of R at each lag
    assert slope == pytest.approx((terms * 1j * omega).real.sum(axis=1), rel=1e-5)
    assert bend == pytest.approx((-terms * omega**2).real.sum(axis=1), rel=1e-5)
    want = np.add.reduceat(n * terms.real, edges, axis=1) / counts
    assert bands == pytest.approx(want, rel=1e-5, abs=1e-6)


def test_phat_average_matches_the_numpy_recursion() -> None:
    rng = np.random.default_rng(2)
    n, start, lam, eps = 30, 3, 0.9, 1e-3
    avg = np.full(n, np.nan, dtype=np.complex64)  # whatever the buffer held before
    auto = np.full(n, np.nan, dtype=np.float32)
    gv = np.empty(2 * n, dtype=np.float32)
    ref_avg = ref_auto = None
    for hop in range(4):
        spec = (rng.standard_normal((2, 40)) + 1j * rng.standard_normal((2, 40))).astype(
            np.complex64
        )
        phat_average(spec, start, avg, auto, lam, hop == 0, eps, gv)
        cross = spec[1, start : start + n] * np.conj(spec[0, start : start + n])
        if ref_avg is None:
            ref_avg, ref_auto = cross, np.abs(cross)
        else:
            ref_avg = lam * ref_avg + (1 - lam) * cross
            ref_auto = lam * ref_auto + (1 - lam) * np.abs(cross)
        weighted = ref_avg / (ref_auto + eps * ref_auto.mean() + 1e-30)
        assert gv.view(np.complex64) == pytest.approx(weighted, rel=1e-5)


def test_refine_peaks_parabola_and_newton_steps_sorted_highest_first() -> None:
    lags = np.arange(-8, 9) * 1e-5
    curve = np.exp(-(((lags - 2.3e-5) / 2e-5) ** 2)) + 0.5 * np.exp(-(((lags + 5e-5) / 2e-5) ** 2))
    idx = np.array([3, 10], dtype=np.intp)  # the lower peak first: the result is re-ordered
    n = 6
    basis = np.zeros((lags.size // 2 + 1, 2 * n), dtype=np.float32)
    gv = np.zeros(2 * n, dtype=np.float32)
    taus, heights, _ = refine_peaks(idx, curve, basis, gv, np.ones(n),
                                    np.zeros(1, dtype=np.intp), np.ones(1), lags, 7e-5, False,
                                    False)
    a, b, c = curve[9], curve[10], curve[11]
    want = lags[10] + 0.5 * (a - c) / (a - 2 * b + c) * 1e-5
    assert taus[0] == pytest.approx(want, rel=1e-12) and heights[0] == curve[10]
    assert taus[1] == pytest.approx(lags[3] + 0.5 * (curve[2] - curve[4]) /
                                    (curve[2] - 2 * curve[3] + curve[4]) * 1e-5, rel=1e-12)
    # Newton on a zero cross-spectrum: no step (R'' = 0), heights kept, equal ones in order
    flat = np.full(lags.size, 0.25)
    taus, heights, _ = refine_peaks(idx, flat, basis, gv, np.ones(n), np.zeros(1, dtype=np.intp),
                                    np.ones(1), lags, 7e-5, True, False)
    assert taus.tolist() == [lags[3], lags[10]] and heights.tolist() == [0.25, 0.25]

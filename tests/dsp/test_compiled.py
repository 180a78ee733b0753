"""The compiled per-hop loops agree with the numpy expressions they replace."""

from __future__ import annotations

import numpy as np
import pytest

from service.dsp.compiled import newton_and_bands, phat_average, refine_peaks, segment_stats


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


def test_newton_and_bands_matches_the_matrix_products() -> None:
    rng = np.random.default_rng(1)
    n, lags = 40, 9
    omega = np.linspace(100.0, 20000.0, n)
    basis = rng.standard_normal((lags, 2 * n)).astype(np.float32)
    gv = rng.standard_normal(2 * n).astype(np.float32)
    edges = np.array([0, 10, 25], dtype=np.intp)
    idx = np.array([2, 5], dtype=np.intp)
    counts = np.diff(np.append(edges, n))
    slope, bend, bands = newton_and_bands(idx, basis, gv, omega, edges, n / counts, True)
    rows = basis[idx].astype(np.float64)
    g = gv.astype(np.float64)
    gr, gi = g[0::2], g[1::2]
    w1 = np.empty(2 * n)
    w1[0::2], w1[1::2] = -omega * gi, omega * gr
    w2 = np.repeat(-(omega**2), 2) * g
    assert slope == pytest.approx(rows @ w1, rel=1e-6)
    assert bend == pytest.approx(rows @ w2, rel=1e-6)
    contrib = n * (rows[:, 0::2] * gr + rows[:, 1::2] * gi)
    assert bands == pytest.approx(np.add.reduceat(contrib, edges, axis=1) / counts, rel=1e-6)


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
    basis = np.zeros((lags.size, 2 * n), dtype=np.float32)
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

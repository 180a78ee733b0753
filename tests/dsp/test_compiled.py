"""The compiled per-hop loops agree with the numpy expressions they replace."""

from __future__ import annotations

import numpy as np
import pytest

from service.dsp.compiled import newton_and_bands, segment_stats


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
    slope, bend, bands = newton_and_bands(idx, basis, gv, omega, edges, float(n), True)
    rows = basis[idx].astype(np.float64)
    g = gv.astype(np.float64)
    gr, gi = g[0::2], g[1::2]
    w1 = np.empty(2 * n)
    w1[0::2], w1[1::2] = -omega * gi, omega * gr
    w2 = np.repeat(-(omega**2), 2) * g
    assert slope == pytest.approx(rows @ w1, rel=1e-6)
    assert bend == pytest.approx(rows @ w2, rel=1e-6)
    contrib = n * (rows[:, 0::2] * gr + rows[:, 1::2] * gi)
    counts = np.diff(np.append(edges, n))
    assert bands == pytest.approx(np.add.reduceat(contrib, edges, axis=1) / counts, rel=1e-6)

"""The faster renderer renders what the straightforward algorithms render.

``BlockConvolver`` is a uniformly partitioned overlap-save (FFT of 2 blocks, frequency-domain
delay line); ``FastRirs`` reuses scratch buffers.
Each is checked against the direct computation.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import fft as sfft
from scipy import signal as sps

from service.scene import DEFAULT_SCENE
from service.sources.fast_rir import FDL, FDL2, BlockConvolver, FastRirs, crossfade_window

SOURCES = np.array([(*p, 1.2) for p in DEFAULT_SCENE.sources])
MICS = np.array([[2.1, 0.75, 1.2], [1.9, 0.76, 1.2]])


def _reference_blocks(dry: np.ndarray, rirs: list[np.ndarray], block: int) -> np.ndarray:
    """(n_blocks * block, n_mics): block k crossfades from rirs[k - 1] to rirs[k] (np.convolve).

    dry (n_sources, n_blocks * block); rirs[k] (n_mics, n_sources, length_k).
    """
    n_mics, n_src = rirs[0].shape[:2]
    n = dry.shape[1]

    def conv(h: np.ndarray) -> np.ndarray:
        return np.stack(
            [sum(np.convolve(dry[s], h[m, s])[:n] for s in range(n_src)) for m in range(n_mics)],
            axis=1,
        )

    full = [conv(h) for h in rirs]
    fade = crossfade_window(block)[:, None]
    out = np.empty((n, n_mics))
    for k in range(n // block):
        now = slice(k * block, (k + 1) * block)
        before = full[max(k - 1, 0)][now]
        out[now] = before + fade * (full[k][now] - before)
    return out


@pytest.mark.parametrize(("block", "length"), [(128, 300), (257, 1000), (1536, 7195), (64, 64)])
def test_partitioned_convolver_equals_the_reference_convolution(block: int, length: int) -> None:
    rng = np.random.default_rng(block)
    n_blocks = 9
    dry = rng.standard_normal((3, n_blocks * block))
    # new RIRs on blocks 3 and 4 (back to back), 7 (shorter than the first)
    change = {3: length, 4: length, 7: max(1, length - block - 5)}
    rirs, current = [], rng.standard_normal((2, 3, length))
    conv = BlockConvolver(current, block)
    out = []
    for k in range(n_blocks):
        new = rng.standard_normal((2, 3, change[k])) if k in change else None
        out.append(conv.process(dry[:, k * block : (k + 1) * block], new))
        current = current if new is None else new
        rirs.append(current)
    expected = _reference_blocks(dry, rirs, block)
    error = np.max(np.abs(np.concatenate(out) - expected)) / np.max(np.abs(expected))
    assert error < 1e-9


def test_partitioned_convolver_rejects_longer_rirs() -> None:
    conv = BlockConvolver(np.zeros((2, 1, 300)), 128)  # 3 partitions: up to 384 samples
    conv.process(np.zeros((1, 128)), np.zeros((2, 1, 384)))
    with pytest.raises(ValueError, match="longer"):
        conv.process(np.zeros((1, 128)), np.zeros((2, 1, 385)))


def _reference_rirs(fast: FastRirs, mics: np.ndarray) -> np.ndarray:
    """The straightforward Farrow rendering: trains by bincount, padded FFTs, sosfiltfilt."""
    d = np.linalg.norm(mics[:, :, None] - fast._images[None], axis=1)  # (n_mics, N)
    delay = d * (fast.fs / fast.c) + FDL2
    whole = np.floor(delay)
    rows = np.arange(len(mics))[:, None] * fast.n_sources + fast._owner
    cell = (rows * fast.length + whole.astype(int)).ravel()
    term, u = (fast._damping / d).ravel(), (delay - whole - 0.5).ravel()
    n_rirs = len(mics) * fast.n_sources
    trains = np.stack(
        [np.bincount(cell, term * u**p, minlength=n_rirs * fast.length) for p in range(6)]
    ).reshape(6, n_rirs, fast.length)
    spectra = np.einsum("pkf,pf->kf", sfft.rfft(trains, fast._nfft, axis=2), fast._coef_spectra)
    h = sfft.irfft(spectra, fast._nfft, axis=1)[:, FDL2 : FDL2 + fast.length]
    assert fast._nfft >= fast.length + FDL
    h = sps.sosfiltfilt(fast._hpf, h, axis=1)
    return h.reshape(len(mics), fast.n_sources, fast.length)


@pytest.mark.parametrize("fs", [16000, 48000])
def test_fast_rirs_equal_the_straightforward_rendering(fs: int) -> None:
    fast = FastRirs(DEFAULT_SCENE.room_size, SOURCES, 0.694, 21, fs, 343.0)
    other = MICS + np.array([0.31, 0.42, 0.0])
    first = fast.rirs(MICS)
    for mics in (MICS, other, MICS[:1]):  # reused scratch must not leak between calls
        expected = _reference_rirs(fast, mics)
        got = fast.rirs(mics)
        assert got.shape == expected.shape
        assert np.max(np.abs(got - expected)) <= 1e-12 * np.max(np.abs(expected))
    np.testing.assert_array_equal(fast.rirs(MICS), first)

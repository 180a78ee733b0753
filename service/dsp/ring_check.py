"""The check of a hop's newest samples and the windowing of the frame, in one compiled pass over
the ring (``TdoaTracker``'s hop), and the rules of every frame check (``gcc_phat.check_frame``
calls them on a window as a ring of its own).

A check and a windowing as two calls, each with its argument checks, a view or a copy of the
segment and a handful of numpy reductions around it, spent a few microseconds of a 32 ms hop
on dispatch. Here both read the ring in place. The statistics are float64 sums in sample
order, per channel (no fastmath), and the windowing is ``compiled.window_ring``.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
import numpy.typing as npt

from service.dsp.compiled import window_ring
from service.dsp.config import GccPhatConfig
from service.dsp.ring_buffer import RingBuffer

Float32Array = npt.NDArray[np.float32]

# verdict codes of ``check_and_window``, in the order of ``VERDICTS`` (``gcc_phat.FrameCheck``)
OK, NON_FINITE, SILENT, CLIPPED = range(4)

# a channel whose RMS exceeds 1000 FS: a corrupt float sample (the averaging's float32 squares
# overflow near 1e19, ``compiled.phat_average``), judged as clipping
ABSURD_VARIANCE = 1e6


class CheckLimits(NamedTuple):
    """``check_frame``'s thresholds as the compiled check takes them: clip level [FS], the silence
    floor as a variance [FS^2], and the clipped samples allowed in a segment of ``n`` frames."""

    clip_level: float
    silence_var: float
    max_clipped_fraction: float

    @classmethod
    def of(cls, config: GccPhatConfig) -> CheckLimits:
        return cls(config.clip_level, config.silence_rms**2, config.max_clipped_fraction)

    def max_clipped(self, n: int) -> int:
        """Samples at full scale tolerated in ``n`` frames (``check_frame``'s rule)."""
        return max(1, int(self.max_clipped_fraction * n))


@numba.njit(cache=True, nogil=True)
def _rows_stats(data: Float32Array, lo: int, hi: int, first0: float, first1: float,
                clip_level: float, acc: npt.NDArray[np.float64]) -> bool:
    """Rows lo ... hi - 1 of the ring added to ``acc`` (6,): per channel the sums of x - first
    and of its square, and the samples with |x| >= clip_level; False at a non-finite sample.
    Both channels in one pass: four independent float64 chains instead of two after two (each
    sum still in sample order)."""
    total0, square0, clipped0 = acc[0], acc[1], acc[2]
    total1, square1, clipped1 = acc[3], acc[4], acc[5]
    for row in range(lo, hi):
        x0 = float(data[row, 0])
        x1 = float(data[row, 1])
        if not (np.isfinite(x0) and np.isfinite(x1)):
            return False
        d0 = x0 - first0  # removes a DC offset exactly before squaring
        d1 = x1 - first1
        total0 += d0
        square0 += d0 * d0
        total1 += d1
        square1 += d1 * d1
        clipped0 += 1.0 if abs(x0) >= clip_level else 0.0
        clipped1 += 1.0 if abs(x1) >= clip_level else 0.0
    acc[0], acc[1], acc[2] = total0, square0, clipped0
    acc[3], acc[4], acc[5] = total1, square1, clipped1
    return True


@numba.njit(cache=True, nogil=True)
def segment_stats(data: Float32Array, start: int, n: int,
                  clip_level: float) -> tuple[bool, float, float, int]:
    """One pass over the n ring rows from ``start`` (wrapping) of ``data`` (capacity, 2)
    float32: (all finite, the variance of each channel's samples less its first one, samples
    with |x| >= clip_level)."""
    cap = data.shape[0]
    first0, first1 = float(data[start, 0]), float(data[start, 1])
    acc = np.zeros(6)
    head = min(n, cap - start)  # rows before the wrap, then the rest from row 0
    if not _rows_stats(data, start, start + head, first0, first1, clip_level, acc):
        return False, 0.0, 0.0, 0
    if not _rows_stats(data, np.intp(0), n - head, first0, first1, clip_level, acc):  # no literal
        return False, 0.0, 0.0, 0
    mean0, mean1 = acc[0] / n, acc[3] / n
    var0 = acc[1] / n - mean0 * mean0
    var1 = acc[4] / n - mean1 * mean1
    return True, var0, var1, int(acc[2] + acc[5])


@numba.njit(cache=True, nogil=True)
def check_and_window(data: Float32Array, end: int, n: int, clip_level: float,
                     silence_var: float, max_clipped: int, absurd_var: float,
                     window: Float32Array, out: Float32Array, windowed: bool) -> int:
    """The verdict (a code above) of ``check_frame`` on the n frames of the ring ``data``
    (capacity, 2) float32 [FS] that end just before row ``end`` (modulo the capacity); when it
    is OK and ``windowed``, ``out`` (2, window.size) also gets the latest window.size frames
    times ``window``, channel-major (``compiled.window_ring``)."""
    start = (end - n) % data.shape[0]
    finite, var0, var1, clipped = segment_stats(data, start, n, clip_level)
    if not finite:
        return NON_FINITE
    # the order of check_frame's tests: max of the variances, then their min, then clipping
    if var0 > absurd_var or var1 > absurd_var:  # no converter gives this: garbage, not sound
        return CLIPPED
    if var0 <= silence_var or var1 <= silence_var:
        return SILENT
    if clipped > max_clipped:
        return CLIPPED
    if windowed:
        window_ring(data, end, window, out)
    return OK


class RingCheck:
    """``check_and_window`` of the ring's newest hop (the first window: every frame it holds,
    as no earlier hop judged them), the limits of ``config`` and the ring bound once: a hop's
    call is one compiled call and a few integer operations.

    window (frame_length,) float32 as ``check_and_window``'s. The output buffer is given at
    each call, not kept: it belongs to the FFT, and a copied or unpickled front-end makes its
    own (``fft.StereoSpectra.__reduce__``), which a kept reference would miss.
    """

    def __init__(self, ring: RingBuffer, config: GccPhatConfig, window: Float32Array) -> None:
        self._data, _ = ring.storage()  # written in place by the ring: the same array for ever
        self._limits = CheckLimits.of(config)
        self._frame, self._hop = config.frame_length, config.hop
        self._hop_clipped = self._limits.max_clipped(config.hop)
        self._window = window

    def __call__(self, total: int, windowed: bool, out: Float32Array) -> int:
        """The verdict code of the hop ending at ``total`` frames written; ``out`` (2,
        frame_length) float32 the windowed frame when ``windowed`` and OK."""
        hop, limits = self._hop, self._limits
        n = total if total <= self._frame else hop
        clipped = self._hop_clipped if n == hop else limits.max_clipped(n)
        return check_and_window(self._data, total % self._data.shape[0], n, limits.clip_level,
                                limits.silence_var, clipped, ABSURD_VARIANCE, self._window,
                                out, windowed)


def warm_up() -> None:
    """Compile (or load from the cache) the compiled check for the ring's types."""
    out = np.zeros((2, 3), dtype=np.float32)
    check_and_window(np.ones((4, 2), dtype=np.float32), 1, 3, 0.99, 1e-8, 1, ABSURD_VARIANCE,
                     np.ones(3, dtype=np.float32), out, True)

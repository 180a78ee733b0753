"""The check of a hop's newest samples and the windowing of the frame, in one compiled pass over
the ring (``TdoaTracker``'s hop).

``gcc_phat.check_frame`` on the ring's latest segment and ``RingBuffer.window_latest`` did the
same work as two calls, each with its argument checks, a view or a copy of the segment and a
handful of numpy reductions around it: a few microseconds of a 32 ms hop spent on dispatch. Here
both read the ring in place. The statistics are those of ``compiled.segment_stats`` operation for
operation (float64 sums in sample order, channel 0 then 1; no fastmath) and the windowing is
``compiled.window_ring``, so the verdicts and the FFT's input are the same to the bit.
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
    """``check_frame``'s thresholds as the kernel takes them: clip level [FS], the silence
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
def _channel_stats(data: Float32Array, start: int, n: int, ch: int,
                   clip_level: float) -> tuple[bool, float, int]:
    """``segment_stats`` of one channel of the n ring rows from ``start`` (wrapping): (all
    finite, variance of the samples less their first one, samples with |x| >= clip_level)."""
    cap = data.shape[0]
    row = start
    first = float(data[row, ch])
    total = 0.0
    square = 0.0
    clipped = 0
    for _ in range(n):
        x = float(data[row, ch])
        if not np.isfinite(x):
            return False, 0.0, 0
        d = x - first  # removes a DC offset exactly before squaring
        total += d
        square += d * d
        if abs(x) >= clip_level:
            clipped += 1
        row += 1
        if row == cap:
            row = 0
    mean = total / n
    return True, square / n - mean * mean, clipped


@numba.njit(cache=True, nogil=True)
def check_and_window(data: Float32Array, end: int, n: int, clip_level: float,
                     silence_var: float, max_clipped: int, absurd_var: float,
                     window: Float32Array, out: Float32Array, windowed: bool) -> int:
    """The verdict (a code above) of ``check_frame`` on the n frames of the ring ``data``
    (capacity, 2) float32 [FS] that end just before row ``end`` (modulo the capacity); when it
    is OK and ``windowed``, ``out`` (2, window.size) also gets the latest window.size frames
    times ``window``, channel-major (``compiled.window_ring``)."""
    start = (end - n) % data.shape[0]
    finite0, var0, clipped0 = _channel_stats(data, start, n, 0, clip_level)
    if not finite0:
        return NON_FINITE
    finite1, var1, clipped1 = _channel_stats(data, start, n, 1, clip_level)
    if not finite1:
        return NON_FINITE
    # the order of check_frame's tests: max of the variances, then their min, then clipping
    if var0 > absurd_var or var1 > absurd_var:  # no converter gives this: garbage, not sound
        return CLIPPED
    if var0 <= silence_var or var1 <= silence_var:
        return SILENT
    if clipped0 + clipped1 > max_clipped:
        return CLIPPED
    if windowed:
        window_ring(data, end, window, out)
    return OK


def check_ring(ring: RingBuffer, n: int, limits: CheckLimits, window: Float32Array,
               out: Float32Array, windowed: bool) -> int:
    """``check_and_window`` on the ring's latest ``n`` frames (at most what it holds; the
    window at most as long): the verdict code; ``out`` the windowed frame when asked and OK."""
    data, end = ring.storage()
    return check_and_window(data, end, n, limits.clip_level, limits.silence_var,
                            limits.max_clipped(n), ABSURD_VARIANCE, window, out, windowed)


def warm_up() -> None:
    """Compile (or load from the cache) the kernel for the ring's types."""
    out = np.zeros((2, 3), dtype=np.float32)
    check_and_window(np.ones((4, 2), dtype=np.float32), 1, 3, 0.99, 1e-8, 1, ABSURD_VARIANCE,
                     np.ones(3, dtype=np.float32), out, True)

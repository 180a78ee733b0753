"""Fixed-capacity stereo float32 ring buffer with a monotonic sample counter.

The writer (an audio callback or a file reader) copies blocks of any size in; the reader takes the
latest window at every hop. Nothing is allocated per write, and ``latest(n, out=...)`` fills a
caller-owned array, so a hop costs one copy of the window and no allocation.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import numpy.typing as npt

from service.dsp.compiled import window_ring
from service.errors import ConfigError

Float32Array = npt.NDArray[np.float32]


class RingBuffer:
    """Stereo (or multichannel) ring of ``capacity_frames`` samples per channel.

    capacity_frames : number of frames kept [samples]; the latest window read must fit in it.
    channels : number of columns (2 for the microphone pair: column 0 is microphone 1).
    total_written : frames written since creation (monotonic, never reset) [samples]; the frame
        with stream index ``total_written - 1`` is the newest.
    """

    def __init__(self, capacity_frames: int, channels: int = 2) -> None:
        if int(capacity_frames) < 1 or int(channels) < 1:
            raise ConfigError(
                f"ring capacity and channels must be >= 1, got {capacity_frames}, {channels}"
            )
        self._data = np.zeros((int(capacity_frames), int(channels)), dtype=np.float32)
        self._total = 0

    @property
    def capacity(self) -> int:
        """Frames kept [samples]."""
        return int(self._data.shape[0])

    @property
    def channels(self) -> int:
        return int(self._data.shape[1])

    @property
    def total_written(self) -> int:
        """Monotonic count of frames ever written [samples]."""
        return self._total

    @property
    def available(self) -> int:
        """Frames that can be read back now: min(total_written, capacity)."""
        return min(self._total, self.capacity)

    def storage(self) -> tuple[Float32Array, int]:
        """The ring's array (capacity, channels) and the row just after the newest frame
        (``total_written`` modulo the capacity): for compiled readers; do not write to it."""
        return self._data, self._total % self._data.shape[0]

    def write(self, block: npt.ArrayLike) -> None:
        """Copy ``block`` (n, channels) into the ring (any n >= 0; only the last capacity kept).

        Values are cast to float32. Raises ConfigError on a wrong number of columns.
        """
        arr = np.asarray(block)
        if arr.ndim != 2 or arr.shape[1] != self.channels:
            raise ConfigError(f"block must be (n, {self.channels}), got {arr.shape}")
        n = int(arr.shape[0])
        if n == 0:
            return
        cap = self.capacity
        if n >= cap:
            start = (self._total + n - cap) % cap
            tail = arr[n - cap :]
            first = cap - start
            self._data[start:] = tail[:first]
            self._data[:start] = tail[first:]
        else:
            start = self._total % cap
            first = min(n, cap - start)
            self._data[start : start + first] = arr[:first]
            if first < n:
                self._data[: n - first] = arr[first:]
        self._total += n

    def write_by_hops(self, samples: np.ndarray | None, n_frames: int, next_end: int,
                      hop: int) -> Iterator[int]:
        """Write ``n_frames`` of ``samples`` ((n_frames, channels); None: silence), stopping
        each time the counter reaches the end of a hop: yields that end (the counter
        value), ``next_end`` first, then every ``hop`` after it. The caller analyses
        the window that ends there before the writing goes on."""
        pos = 0
        while pos < n_frames:
            room = next_end - self._total
            take = min(n_frames - pos, room)
            if samples is None:
                self.write_zeros(take)
            else:
                self.write(samples[pos : pos + take])
            pos += take
            if take == room:
                yield next_end
                next_end += hop

    def write_zeros(self, n_frames: int) -> None:
        """Advance the counter by ``n_frames`` of silence (a gap in the stream), in O(capacity)."""
        n = int(n_frames)
        if n <= 0:
            return
        cap = self.capacity
        if n >= cap:
            self._data.fill(0.0)
        else:
            start = self._total % cap
            first = min(n, cap - start)
            self._data[start : start + first] = 0.0
            self._data[: n - first] = 0.0
        self._total += n

    def latest(self, n_frames: int, out: Float32Array | None = None) -> Float32Array:
        """The newest ``n_frames`` frames, oldest first, as (n_frames, channels) float32.

        With ``out`` given (a float32 array of that shape) it is filled and returned, so a hop
        allocates nothing. Without it a view is returned when the window does not wrap and a
        fresh copy otherwise; do not write to the result. Raises ConfigError when more frames are
        asked than have been written or than the ring holds.
        """
        n = int(n_frames)
        if n < 0 or n > self.available:
            raise ConfigError(f"cannot read {n} frames: {self.available} available")
        cap = self.capacity
        end = self._total % cap
        start = (end - n) % cap
        contiguous = n == 0 or start < end or end == 0
        if out is None:
            if contiguous:
                stop = end if end != 0 else cap
                return self._data[stop - n : stop]
            return np.concatenate((self._data[start:], self._data[:end]))
        if out.shape != (n, self.channels) or out.dtype != np.float32:
            raise ConfigError(
                f"out must be float32 {(n, self.channels)}, got {out.dtype} {out.shape}"
            )
        if contiguous:
            stop = end if end != 0 else cap
            out[:] = self._data[stop - n : stop]
        else:
            first = cap - start
            out[:first] = self._data[start:]
            out[first:] = self._data[:end]
        return out

    def window_latest(self, window: Float32Array, out: Float32Array) -> Float32Array:
        """The newest ``window.size`` frames times ``window`` (n,) float32, channel-major, into
        ``out`` (channels = 2, n) float32: an FFT's input without copying the frame first.
        Raises ConfigError as ``latest`` does, or when the ring is not stereo."""
        n = int(window.size)
        if n > self.available or self.channels != 2:
            raise ConfigError(f"cannot window {n} frames of {self.channels} channels: "
                              f"{self.available} available")
        if window.dtype != np.float32:
            raise ConfigError(f"window must be float32, got {window.dtype}")
        if out.shape != (2, n) or out.dtype != np.float32:
            raise ConfigError(f"out must be float32 (2, {n}), got {out.dtype} {out.shape}")
        window_ring(self._data, self._total % self.capacity, window, out)
        return out

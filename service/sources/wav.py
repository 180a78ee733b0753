"""Replay of an audio file as a frame source (soundfile to read, soxr to resample, streaming).

Any format libsndfile reads works (WAV PCM 16/24/32, float, double, FLAC, ...). Two channels
are picked by index; the file is resampled to the configured rate block by block with
``soxr.ResampleStream`` (equal to a one-shot resampling). Every block has ``block_size``
frames except the last one of the file, which holds what remains. Problems with the file
(missing, empty, truncated, corrupt, unsupported, too few channels) raise ``SourceError``
naming the file and the problem.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import soxr

from service.errors import SourceError
from service.messages import AudioBlock
from service.sources.audio_file import check_channels, open_checked, read_frames
from service.sources.base import SourceBase, SourceStats
from service.sources.config import WavSourceConfig

# Frames read from the file at once when nothing paces the source and nothing resamples it:
# one soundfile call costs ~40 us whatever its size, as much as two hops of analysis.
READ_AHEAD_FRAMES = 1 << 16


class WavSource(SourceBase):
    """Frame source reading an audio file; see the module docstring."""

    def __init__(self, config: WavSourceConfig) -> None:
        super().__init__(config.sample_rate, config.block_size, config.realtime)
        self.config = config
        self.path = Path(config.path)
        self._file = open_checked(self.path)
        try:
            self.file_info = f"{self._file.format}/{self._file.subtype}"
            self.file_sample_rate = int(self._file.samplerate)
            check_channels(self.path, self._file.channels, config.channels)
        except SourceError:
            self._file.close()
            raise
        self._channels = list(config.channels)
        # a stereo file read as it is: decoded straight into the pending buffer
        self._as_is = self._file.channels == 2 and self._channels == [0, 1]
        self._resampler = None
        if self.file_sample_rate != self.sample_rate:
            self._resampler = soxr.ResampleStream(
                self.file_sample_rate,
                self.sample_rate,
                2,
                dtype="float32",
                quality=config.resample_quality,
            )
        self._pending = np.zeros((0, 2), dtype=np.float32)
        self._offset = 0  # frames of _pending already delivered
        self._eof = False
        self._chunk = max(1, round(self.block_size * self.file_sample_rate / self.sample_rate))
        if self._resampler is None and not config.realtime:
            self._chunk = max(self._chunk, READ_AHEAD_FRAMES)  # the blocks are the same

    @property
    def stats(self) -> SourceStats:
        return SourceStats(blocks=self._blocks, frames=self._next_sample)

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def _pull(self) -> None:
        """Read one chunk of the file, resample it and append it to the pending frames."""
        if self._resampler is None and self._as_is:
            self._pull_as_is()
            return
        raw = read_frames(self._file, self.path, self._chunk)[:, self._channels]
        self._eof = raw.shape[0] < self._chunk
        if self._resampler is not None:
            raw = self._resampler.resample_chunk(raw, last=self._eof)
        self._pending = np.concatenate((self._pending[self._offset :], raw))
        self._offset = 0

    def _pull_as_is(self) -> None:
        """``_pull`` of a stereo file at the configured rate: the chunk decoded into a new
        buffer after the frames still pending (one copy of the chunk less; a new buffer, as
        the blocks already given out are views of the old one)."""
        kept = self._pending.shape[0] - self._offset
        pending = np.empty((kept + self._chunk, 2), dtype=np.float32)
        pending[:kept] = self._pending[self._offset :]
        got = read_frames(self._file, self.path, self._chunk, pending[kept:]).shape[0]
        self._eof = got < self._chunk
        self._pending = pending[: kept + got]
        self._offset = 0

    def read(self) -> AudioBlock | None:
        """Next block of ``block_size`` frames (the last may be shorter); None after the end."""
        if self._file.closed:
            raise SourceError(f"{self.path}: source is closed")
        # Paced before the file is read: read right after the last block was handed over, the
        # next one held the GIL (~0.2 ms here) while that block's hop was being computed, and
        # the hop waited for it (``aural-servo bench daemon``). A device's blocks cost nothing.
        self._pace()
        while self._pending.shape[0] - self._offset < self.block_size and not self._eof:
            self._pull()
        if self._pending.shape[0] == self._offset:
            return None
        samples = self._pending[self._offset : self._offset + self.block_size]
        self._offset += samples.shape[0]
        return self._stamp(samples)

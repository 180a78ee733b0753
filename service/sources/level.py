"""Input level per channel of the blocks a source delivers, for the status (a dashboard's meter).

``LevelMeter(source)`` is a source itself: ``read()`` hands each block on unchanged and keeps
its RMS and peak per channel. It runs on the capture thread (a few microseconds per block);
``levels()`` may be called from any thread (the latest values are one tuple, swapped whole).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from service.messages import AudioBlock
from service.sources.base import SourceStats

SILENCE_DBFS = -120.0  # the level reported for digital silence (log of 0) [dBFS]


def dbfs(value: float) -> float:
    """20 log10(value) [dBFS] for a full-scale-1 amplitude; SILENCE_DBFS for 0."""
    return 20.0 * math.log10(value) if value > 10.0 ** (SILENCE_DBFS / 20.0) else SILENCE_DBFS


class LevelMeter:
    """Wraps a block source; the level of the last block read, per channel."""

    def __init__(self, source: Any) -> None:
        self.source = source
        self._last: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())

    def read(self) -> AudioBlock | None:
        block = self.source.read()
        if block is not None and block.n_frames:
            samples = block.samples
            rms = np.sqrt(np.mean(np.square(samples, dtype=np.float64), axis=0))
            peak = np.max(np.abs(samples), axis=0)
            self._last = (tuple(map(float, rms)), tuple(map(float, peak)))
        return block

    @property
    def stats(self) -> SourceStats | None:
        """The wrapped source's counters (None if it keeps none)."""
        return getattr(self.source, "stats", None)

    def levels(self) -> dict[str, list[float]]:
        """{"rms_dbfs": [per channel], "peak_dbfs": [per channel]} of the last block [dBFS];
        empty lists before the first block."""
        rms, peak = self._last
        return {"rms_dbfs": [dbfs(v) for v in rms], "peak_dbfs": [dbfs(v) for v in peak]}

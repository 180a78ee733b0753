"""The frame-source interface shared by the live device, file replay and the simulated room.

A source is a context manager whose ``read()`` returns the next ``AudioBlock`` (``block_size``
frames, (n, 2) float32, column 0 = microphone 1) or ``None`` at the end of the stream.
``first_sample`` grows by the number of frames of each block, plus any frames lost in between
(device drops or reopen gaps), so it stays a clock. ``stats`` is a frozen snapshot of counters.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, Self, runtime_checkable

import numpy as np
import numpy.typing as npt

from service.messages import AudioBlock


@dataclass(frozen=True)
class SourceStats:
    """Counters of one source since it was opened.

    blocks / frames : delivered. overflows : callbacks flagged ``input_overflow`` by the device.
    dropped_frames : frames lost because the capture ring was full or the device was away.
    device_losses : times the device stopped delivering. reopens : successful reopens.
    """

    blocks: int = 0
    frames: int = 0
    overflows: int = 0
    dropped_frames: int = 0
    device_losses: int = 0
    reopens: int = 0


@runtime_checkable
class FrameSource(Protocol):
    """What every source offers. Sources open in their constructor and close in ``close()``."""

    sample_rate: int
    block_size: int

    def read(self) -> AudioBlock | None:
        """Next block, or None when the stream has ended."""
        ...

    @property
    def stats(self) -> SourceStats: ...

    def close(self) -> None: ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class SourceBase:
    """Shared bookkeeping: context manager, block stamping, optional real-time pacing."""

    def __init__(self, sample_rate: int, block_size: int, realtime: bool = False) -> None:
        self.sample_rate = sample_rate
        self.block_size = block_size
        self._realtime = realtime
        self._next_sample = 0
        self._t0: float | None = None
        self._blocks = 0

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Release what the source holds; idempotent."""

    @property
    def next_sample(self) -> int:
        """Stream index of the first sample of the next block."""
        return self._next_sample

    def _skip(self, frames: int) -> None:
        """Account for ``frames`` lost before the next block (keeps first_sample a clock)."""
        self._next_sample += frames

    def _pace(self) -> None:
        """Sleep until the next block is due in real time (pacing, not synchronisation)."""
        if not self._realtime:
            return
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
        due = self._t0 + self._next_sample / self.sample_rate
        if due > now:
            time.sleep(due - now)

    def _stamp(self, samples: npt.NDArray[np.floating]) -> AudioBlock:
        """Wrap (n, 2) samples as the next block and advance the stream index."""
        block = AudioBlock(
            samples=np.ascontiguousarray(samples, dtype=np.float32),
            first_sample=self._next_sample,
            sample_rate=self.sample_rate,
            wall_time=time.monotonic(),
        )
        self._next_sample += block.n_frames
        self._blocks += 1
        return block


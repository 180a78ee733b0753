"""Drive a tracker's identification phase from stream time (the paper's protocol).

Source k plays alone during [k S, (k + 1) S) after the first sample pushed, then all sources
play together. ``IdentificationPhases.advance(block)`` begins and ends the tracker's
identification of each source at those boundaries; the daemon, teaching and the simulations
share it.
"""

from __future__ import annotations

import math

from service.errors import ConfigError
from service.messages import AudioBlock
from service.tracking.tracker import TdoaTracker


class IdentificationPhases:
    """Identification of ``tracker``'s sources, ``seconds_per_source`` [s] each, in order."""

    def __init__(self, tracker: TdoaTracker, seconds_per_source: float) -> None:
        if not (math.isfinite(seconds_per_source) and seconds_per_source > 0):
            raise ConfigError(f"seconds per source must be positive, got {seconds_per_source}")
        self.tracker = tracker
        self.seconds_per_source = seconds_per_source
        self._first_sample: int | None = None
        self.current: int | None = None
        self.done = False

    def advance(self, block: AudioBlock) -> int | None:
        """Call before pushing ``block``: the index of the source identified during it, or None
        once identification is over (then for good)."""
        if self.done:
            return None
        if self._first_sample is None:
            self._first_sample = block.first_sample
        elapsed = (block.first_sample - self._first_sample) / block.sample_rate
        index = math.floor(elapsed / self.seconds_per_source)
        phase = index if index < self.tracker.n_sources else None
        if phase != self.current:
            if self.current is not None:
                self.tracker.end_identification()
            if phase is not None:
                self.tracker.begin_identification(phase)
            self.current = phase
        self.done = phase is None
        return phase

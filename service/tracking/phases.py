"""Drive a tracker's identification phase from stream time (the paper's protocol).

Source k plays alone during [k S, (k + 1) S) after the first sample pushed, then all sources
play together. ``IdentificationPhases.advance(block)`` begins and ends the tracker's
identification of each source at those boundaries; the daemon, teaching and the simulations
share it. With a lead-in ``gap_s`` > 0 each slot starts with that much silence (the sources'
schedule must leave it: the previous source's reverberation decays, and the source's onset
is heard): the TDOA of the onset (``tracking.onset``) then tells which of the slot's peaks is
the direct path.
"""

from __future__ import annotations

import math

from service.errors import ConfigError
from service.messages import AudioBlock
from service.tracking.onset import OnsetTdoa, onset_detector
from service.tracking.tracker import TdoaTracker


class IdentificationPhases:
    """Identification of ``tracker``'s sources, ``seconds_per_source`` [s] each, in order, the
    first ``gap_s`` [s] of each silent."""

    def __init__(self, tracker: TdoaTracker, seconds_per_source: float, gap_s: float = 0.0) -> None:
        if not (math.isfinite(seconds_per_source) and seconds_per_source > 0):
            raise ConfigError(f"seconds per source must be positive, got {seconds_per_source}")
        if not (math.isfinite(gap_s) and 0 <= gap_s < seconds_per_source / 2):
            raise ConfigError(
                f"the identification gap must be in [0, {seconds_per_source / 2}) s (the "
                f"second half of each slot identifies), got {gap_s}"
            )
        self.tracker = tracker
        self.seconds_per_source = seconds_per_source
        self.gap_s = gap_s
        self._first_sample: int | None = None
        self._onset: OnsetTdoa | None = None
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
                self.tracker.end_identification(self._onset_tau())
            if phase is not None:
                self.tracker.begin_identification(phase)
                self._onset = self._new_onset(block.sample_rate)
            self.current = phase
        self.done = phase is None
        if self._onset is not None and phase is not None:
            slot_end = self._first_sample + round((phase + 1) * self.seconds_per_source
                                                  * block.sample_rate)
            inside = max(0, min(block.n_frames, slot_end - block.first_sample))
            self._onset.feed(block.samples[:inside], block.first_sample)  # not the next slot's
        return phase

    def _new_onset(self, sample_rate: int) -> OnsetTdoa | None:
        return onset_detector(self.tracker, sample_rate, self.gap_s) if self.gap_s > 0 else None

    def _onset_tau(self) -> float | None:
        onset, self._onset = self._onset, None
        return None if onset is None else onset.tau_s()

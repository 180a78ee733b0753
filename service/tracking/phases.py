"""Drive a tracker's identification phase from stream time (the paper's protocol).

Source k plays alone during [k S, (k + 1) S) after the first sample pushed, then all sources
play together. ``IdentificationPhases.advance(block)`` begins and ends the tracker's
identification of each source at those boundaries; the daemon, teaching and the simulations
share it. With a lead-in ``gap_s`` > 0 each slot starts with that much silence (the sources'
schedule must leave it: the previous source's reverberation decays, and the source's onset
is heard): the TDOA of the onset (``tracking.onset``) then tells which of the slot's peaks is
the direct path.

Both follow stream time, never the caller's blocks: ``HopSegments`` cuts a block at the
tracker's hop ends, and a piece's phase is that of the hop segment (the newest hop of samples
of a window) holding it, so any cut of the same stream identifies, tracks and feeds the motion
back alike.
"""

from __future__ import annotations

import itertools
import math

from service.errors import ConfigError
from service.messages import AudioBlock
from service.tracking.onset import OnsetTdoa, onset_detector
from service.tracking.tracker import TdoaTracker


class HopSegments:
    """The tracker's hop grid in stream indices: a hop ends at first + frame_length + k hop
    (k >= 0, ``first`` the stream index of the first block), and the grid continues backwards
    by hops down to ``first``. ``cut`` splits blocks on it, so that each piece lies in one hop
    segment and completes at most one hop, at its end: the caller can feed each hop's command
    back before the next hop, whatever the blocks."""

    def __init__(self, frame_length: int, hop: int) -> None:
        if frame_length < 1 or hop < 1:
            raise ConfigError(f"frame_length and hop must be >= 1, got {frame_length}, {hop}")
        self.hop = int(hop)
        self._offset = int(frame_length) % self.hop  # grid points: first + _offset + m hop
        self.first: int | None = None

    @classmethod
    def of(cls, tracker: TdoaTracker) -> HopSegments:
        gcc = tracker.config.gcc
        return cls(gcc.frame_length, gcc.hop)

    def segment_start(self, index: int) -> int:
        """Stream index where the hop segment holding stream index ``index`` begins (``first``
        before the grid's first point). The first block must have been seen (``anchor``)."""
        first = self._anchor_or_raise()
        offset = index - first - self._offset
        if offset < 0:
            return first
        return first + self._offset + offset // self.hop * self.hop

    def anchor(self, block: AudioBlock) -> None:
        """Take the first block's first sample as the stream's first (later blocks: nothing)."""
        if self.first is None:
            self.first = int(block.first_sample)

    def cut(self, block: AudioBlock) -> list[AudioBlock]:
        """``block`` in pieces that end on the grid (views of its samples, its wall time);
        ``[block]`` itself when no grid point falls inside it."""
        self.anchor(block)
        start, n = int(block.first_sample), block.n_frames
        edge = self._next_point(start)
        if edge >= start + n:
            return [block]
        bounds = [0]
        while edge < start + n:
            bounds.append(edge - start)
            edge += self.hop
        bounds.append(n)
        return [AudioBlock(block.samples[a:b], start + a, block.sample_rate, block.wall_time)
                for a, b in itertools.pairwise(bounds)]

    def _next_point(self, index: int) -> int:
        """The grid's first point after stream index ``index``."""
        first = self._anchor_or_raise()
        offset = index - first - self._offset
        if offset < 0:
            return first + self._offset if self._offset > 0 else first + self.hop
        return first + self._offset + (offset // self.hop + 1) * self.hop

    def _anchor_or_raise(self) -> int:
        if self.first is None:
            raise ConfigError("no block seen yet: the hop grid has no origin")
        return self.first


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
        self.segments = HopSegments.of(tracker)
        self._onset: OnsetTdoa | None = None
        self.current: int | None = None
        self.done = False

    def advance(self, block: AudioBlock) -> int | None:
        """Call before pushing ``block``, a piece of one hop segment (``segments.cut``): the
        index of the source identified during that segment, or None once identification is
        over (then for good). A phase begins with the first hop segment that starts in its
        slot."""
        if self.done:
            return None
        segments = self.segments
        segments.anchor(block)
        first = segments.first
        assert first is not None
        elapsed = (segments.segment_start(block.first_sample) - first) / block.sample_rate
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
            slot_end = first + round((phase + 1) * self.seconds_per_source * block.sample_rate)
            inside = max(0, min(block.n_frames, slot_end - block.first_sample))
            self._onset.feed(block.samples[:inside], block.first_sample)  # not the next slot's
        return phase

    def _new_onset(self, sample_rate: int) -> OnsetTdoa | None:
        return onset_detector(self.tracker, sample_rate, self.gap_s) if self.gap_s > 0 else None

    def _onset_tau(self) -> float | None:
        onset, self._onset = self._onset, None
        return None if onset is None else onset.tau_s()

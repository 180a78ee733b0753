"""The TDOA of a source's onset: the direct path before its reflections arrive.

In a reverberant room a source playing alone can give a GCC-PHAT whose highest peak is a
reflection: far from a source, the floor / ceiling image pair or a near wall's image outweighs
the direct sound over a whole analysis window. When the source starts after a silence, the
first milliseconds the microphones hear hold the direct sound only (the earliest reflection,
the floor's, comes 2–3 ms later in a room 2.5 m high): the precedence effect. ``OnsetTdoa``
watches the blocks of one identification slot that begins with a silence (the
``identification.gap_s`` lead-in), finds the first frame whose energy rises ``rise_db`` above
the silence, and measures GCC-PHAT on the ``window_s`` that follow. Identification then takes
the steady-state peak nearest this onset TDOA instead of the highest one.

Plain object, fed synchronously, no thread; it keeps the slot's frame energies (0.5 ms each)
and, once found, the onset segment.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from service.messages import FloatArray

if TYPE_CHECKING:
    from service.tracking.tracker import TdoaTracker

FRAME_S = 0.5e-3  # energy frames of the onset detector [s]
REFERENCE_S = 10e-3  # the background an onset must rise above [s] ...
GUARD_S = 5e-3  # ... ending this long before the frame tested (a fade-in is a few ms long)
UPSAMPLE = 16  # lag grid of the onset GCC: 1 / (16 fs), refined by a parabola
MIN_HEIGHT = 0.1  # an onset GCC peak lower than this is no coherent onset [1]
ONSET_EARLY_S, ONSET_LATE_S = 0.05, 0.15  # where an onset is looked for around the gap's end


@dataclass(frozen=True)
class OnsetEstimate:
    """tau_s [s] (positive when the source is nearer microphone 1) and the GCC-PHAT height of
    the onset peak [1]; onset_sample: stream index where the rise was detected."""

    tau_s: float
    height: float
    onset_sample: int


class OnsetTdoa:
    """The onset TDOA of one source in a slot that starts silent.

    sample_rate [Hz]; max_tau_s = A (1 + margin) [s], the lag search range; quiet_s and
    latest_s: the onset counts only between these times after the first sample fed [s] (the
    player starts the source at the end of the gap: a click earlier in the gap, or later, is
    not its onset); rise_db: how far the onset frame's
    energy must be above the frames of the REFERENCE_S before it; window_s: the analysed
    segment after the onset.
    """

    def __init__(self, sample_rate: int, max_tau_s: float, quiet_s: float,
                 latest_s: float = math.inf, rise_db: float = 6.0, window_s: float = 2.5e-3,
                 lead_s: float = 2e-3) -> None:
        self.sample_rate = sample_rate
        self.max_tau_s = max_tau_s
        self._frame = max(1, round(FRAME_S * sample_rate))
        self._reference_frames = max(2, round(REFERENCE_S / FRAME_S))
        self._guard = max(1, round(GUARD_S / FRAME_S))
        self._quiet_frames = max(int(quiet_s * sample_rate) // self._frame,
                                 self._reference_frames + self._guard)
        self._latest_frames = int(min(latest_s, 1e6) * sample_rate) // self._frame
        self._rise = 10.0 ** (rise_db / 10.0)
        self._lead = max(1, round(lead_s * sample_rate))  # the segment starts before the rise
        self._length = self._lead + max(8, round(window_s * sample_rate))
        self._pending = np.zeros((0, 2))
        self._energies = np.zeros(0)  # the slot's frame energies so far
        self._frame_start: int | None = None  # stream index of the next frame
        self._history = np.zeros((0, 2))  # the frames kept for the segment's lead
        self._segment: FloatArray | None = None
        self._onset: int | None = None

    def feed(self, samples: FloatArray, first_sample: int) -> None:
        """samples (n, 2) float, the next block of the slot; first_sample its stream index."""
        block = np.asarray(samples, dtype=float)
        if self._onset is not None:
            if self._segment is not None and len(self._segment) < self._length:
                self._segment = np.concatenate([self._segment, block])[: self._length]
            return
        if self._energies.size >= self._latest_frames:
            return  # past the time an onset may come: nothing more to look at
        if self._frame_start is None:
            self._frame_start = first_sample
        data = np.concatenate([self._pending, block])
        n_frames = len(data) // self._frame
        used = n_frames * self._frame
        frames = data[:used].reshape(n_frames, self._frame, 2)
        with np.errstate(over="ignore", invalid="ignore"):
            energies = np.mean(frames * frames, axis=(1, 2))
        start = self._first_rise(energies)
        if start is not None:
            offset = start * self._frame
            self._onset = self._frame_start + offset
            lead = np.concatenate([self._history, data[:offset]])[-self._lead:]
            self._segment = np.concatenate([lead, data[offset:]])[: self._length]
            return
        self._history = np.concatenate([self._history, data[:used]])[-self._lead:]
        self._pending = data[used:]
        self._frame_start += used

    def estimate(self) -> OnsetEstimate | None:
        """The onset TDOA, or None: no rise seen, segment incomplete, a silent channel, a
        non-finite sample, or a peak under MIN_HEIGHT (no coherent onset)."""
        seg = self._segment
        if seg is None or len(seg) < self._length or self._onset is None:
            return None
        if not np.all(np.isfinite(seg)) or not (np.any(seg[:, 0]) and np.any(seg[:, 1])):
            return None
        tau, height = onset_gcc_peak(seg, self.sample_rate, self.max_tau_s)
        if height < MIN_HEIGHT:
            return None
        return OnsetEstimate(tau, height, self._onset)

    def tau_s(self) -> float | None:
        """The onset TDOA [s] of ``estimate()``, or None."""
        estimate = self.estimate()
        return None if estimate is None else estimate.tau_s

    def _first_rise(self, energies: FloatArray) -> int | None:
        """Index in ``energies`` (this block's frames) of the first frame above rise x the
        median of the REFERENCE_S of frames that end GUARD_S before it, once the slot has
        run quiet_s: a rise spread over a fade-in is measured against the level before it
        (the previous source's decaying tail). A non-finite frame is never a rise nor part of
        a background."""
        energies = np.where(np.isfinite(energies), energies, np.nan)  # never a rise
        history = np.concatenate([self._energies, energies])
        first_new = history.size - energies.size
        tested = np.arange(max(first_new, self._quiet_frames),
                           min(history.size, self._latest_frames))
        if tested.size == 0:
            self._energies = history
            return None
        windows = np.lib.stride_tricks.sliding_window_view(history, self._reference_frames)
        reference = windows[tested - self._reference_frames - self._guard]
        if np.isnan(reference).any():  # rare (a bad block): the slow path
            with warnings.catch_warnings():  # a reference of NaN frames only: no background
                warnings.simplefilter("ignore", RuntimeWarning)
                background = np.nanmedian(reference, axis=1)
        else:
            background = np.median(reference, axis=1)
        level = history[tested]
        rises = np.where(background > 0, level > self._rise * background, level > 0)
        rises &= np.isfinite(background)
        hits = np.nonzero(rises)[0]
        self._energies = history
        if hits.size == 0:
            return None
        return int(tested[hits[0]] - first_new)


def onset_detector(tracker: TdoaTracker, sample_rate: int, gap_s: float) -> OnsetTdoa:
    """The detector of one identification slot of ``tracker``'s that starts with ``gap_s``
    [s] of silence: lags up to A + the front-end's margin; the onset expected at gap_s, from
    ONSET_EARLY_S before (a block's misalignment, the player's latency) to ONSET_LATE_S
    after (propagation, output latency), and not before gap_s / 2 (the tail's decay)."""
    reach = tracker.mics.max_tau + tracker.config.gcc.margin_samples / sample_rate
    earliest = max(gap_s - ONSET_EARLY_S, 0.5 * gap_s)
    return OnsetTdoa(sample_rate, reach, quiet_s=earliest, latest_s=gap_s + ONSET_LATE_S)


def onset_gcc_peak(segment: FloatArray, sample_rate: int, max_tau_s: float) -> tuple[float, float]:
    """(tau [s], height [1]) of the highest GCC-PHAT value over |tau| <= max_tau_s for segment
    (n, 2) (column 0 microphone 1): an irfft UPSAMPLE x zero-padded, then a parabola through
    the highest lag and its neighbours. height: 1 for one clean delay."""
    n_fft = 1 << max(4, math.ceil(math.log2(2 * len(segment))))
    spectra = np.fft.rfft(segment, n_fft, axis=0)
    cross = spectra[:, 1] * np.conj(spectra[:, 0])  # peaks at +tau * fs: mic 2 lags
    magnitude = np.abs(cross)
    cross = np.where(magnitude > 1e-12 * max(float(magnitude.max()), 1e-300),
                     cross / np.maximum(magnitude, 1e-300), 0.0)
    cross[0] = 0.0  # DC carries no delay
    n_up = n_fft * UPSAMPLE
    curve = np.fft.irfft(cross, n_up) * n_up / (2.0 * (len(cross) - 1))
    reach = min(int(max_tau_s * sample_rate * UPSAMPLE), n_up // 2 - 2)
    lags = np.arange(-reach, reach + 1)
    values = curve[lags]  # negative lags wrap around
    best = int(np.argmax(values))
    shift = 0.0
    if 0 < best < len(values) - 1:
        left, mid, right = values[best - 1], values[best], values[best + 1]
        denom = left - 2.0 * mid + right
        shift = 0.5 * (left - right) / denom if denom < 0 else 0.0
    tau = (lags[best] + shift) / (sample_rate * UPSAMPLE)
    return float(tau), float(values[best])

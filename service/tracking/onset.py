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

Plain object, fed synchronously; no thread, no allocation beyond the short onset segment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from service.messages import FloatArray

FRAME_S = 0.5e-3  # energy frames of the onset detector [s]
REFERENCE_S = 10e-3  # the background an onset must rise above [s] ...
GUARD_S = 5e-3  # ... ending this long before the frame tested (a fade-in is a few ms long)
LAG_STEP_S = 0.5e-6  # lag grid of the onset GCC [s]; it only has to pick a peak


@dataclass(frozen=True)
class OnsetEstimate:
    """tau_s [s] (positive when the source is nearer microphone 1) and the GCC-PHAT height of
    the onset peak [1]; onset_sample: stream index where the rise was detected."""

    tau_s: float
    height: float
    onset_sample: int


class OnsetTdoa:
    """The onset TDOA of one source in a slot that starts silent.

    sample_rate [Hz]; max_tau_s = A (1 + margin) [s], the lag search range; quiet_s: how long
    the slot is silent at least before an onset counts; rise_db: how far the onset frame's
    energy must be above the frames of the REFERENCE_S before it; window_s: the analysed
    segment after the onset.
    """

    def __init__(self, sample_rate: int, max_tau_s: float, quiet_s: float,
                 rise_db: float = 6.0, window_s: float = 2.5e-3, lead_s: float = 2e-3) -> None:
        self.sample_rate = sample_rate
        self.max_tau_s = max_tau_s
        self._frame = max(1, round(FRAME_S * sample_rate))
        self._quiet_frames = max(2, int(quiet_s * sample_rate) // self._frame)
        self._reference_frames = max(2, round(REFERENCE_S / FRAME_S))
        self._guard = max(1, round(GUARD_S / FRAME_S))
        self._rise = 10.0 ** (rise_db / 10.0)
        self._lead = max(1, round(lead_s * sample_rate))  # the segment starts before the rise
        self._length = self._lead + max(8, round(window_s * sample_rate))
        self._pending = np.zeros((0, 2))
        self._energies: list[float] = []
        self._frame_start: int | None = None  # stream index of the next frame
        self._history = np.zeros((0, 2))  # the frames kept for the segment's lead
        self._segment: FloatArray | None = None
        self._onset: int | None = None

    @property
    def detected(self) -> bool:
        return self._onset is not None

    def feed(self, samples: FloatArray, first_sample: int) -> None:
        """samples (n, 2) float, the next block of the slot; first_sample its stream index."""
        block = np.asarray(samples, dtype=float)
        if self._onset is not None:
            if self._segment is not None and len(self._segment) < self._length:
                self._segment = np.concatenate([self._segment, block])[: self._length]
            return
        if self._frame_start is None:
            self._frame_start = first_sample
        data = np.concatenate([self._pending, block])
        n_frames = len(data) // self._frame
        for k in range(n_frames):
            frame = data[k * self._frame:(k + 1) * self._frame]
            energy = float(np.mean(frame * frame))
            if self._rises(energy):
                start = k * self._frame
                self._onset = self._frame_start + start
                lead = np.concatenate([self._history, data[:start]])[-self._lead:]
                self._segment = np.concatenate([lead, data[start:]])[: self._length]
                return
            self._energies.append(energy)
        used = n_frames * self._frame
        self._history = np.concatenate([self._history, data[:used]])[-self._lead:]
        self._pending = data[used:]
        self._frame_start += used

    def estimate(self) -> OnsetEstimate | None:
        """The onset TDOA, or None: no rise seen, segment incomplete, silent or not finite."""
        seg = self._segment
        if seg is None or len(seg) < self._length or self._onset is None:
            return None
        if not np.all(np.isfinite(seg)) or not np.any(seg):
            return None
        tau, height = onset_gcc_peak(seg, self.sample_rate, self.max_tau_s)
        return OnsetEstimate(tau, height, self._onset)

    def _rises(self, energy: float) -> bool:
        """Above rise x the median of the REFERENCE_S of frames that end GUARD_S before this
        one, once the silence has lasted quiet_s: a rise spread over a source's fade-in is
        measured against the level before it (a decaying tail of the previous source)."""
        if len(self._energies) < max(self._quiet_frames, self._guard + 2):
            return False
        before = self._energies[-(self._reference_frames + self._guard):-self._guard]
        background = float(np.median(before))
        return energy > self._rise * background if background > 0 else energy > 0


def onset_gcc_peak(segment: FloatArray, sample_rate: int, max_tau_s: float) -> tuple[float, float]:
    """(tau [s], height [1]) of the highest GCC-PHAT value over |tau| <= max_tau_s, on a
    LAG_STEP_S grid, for segment (n, 2): column 0 microphone 1, column 1 microphone 2."""
    n_fft = 1 << max(4, math.ceil(math.log2(2 * len(segment))))
    spectra = np.fft.rfft(segment, n_fft, axis=0)
    cross = spectra[:, 0] * np.conj(spectra[:, 1])
    magnitude = np.abs(cross)
    cross = np.where(magnitude > 1e-12 * max(float(magnitude.max()), 1e-300),
                     cross / np.maximum(magnitude, 1e-300), 0.0)
    cross[0] = 0.0  # DC carries no delay
    freqs = np.fft.rfftfreq(n_fft, 1.0 / sample_rate)
    lags = np.arange(-max_tau_s, max_tau_s + LAG_STEP_S / 2, LAG_STEP_S)
    curve = np.real(np.exp(-2j * np.pi * np.outer(lags, freqs)) @ cross) / len(freqs)
    best = int(np.argmax(curve))
    return float(lags[best]), float(curve[best])

"""When each simulated source plays: the identification phase, then all together.

Identification (as in the paper, Sec. IV-A): source 0 alone for ``identification_s``, then
source 1 alone, ... then every source together, except during its own ``off_intervals``
(given in seconds after the end of identification). Times are stream times [s]
(first_sample / sample_rate). Switching ramps over ``fade_s`` with a raised cosine. With
``lead_in_s`` each source is silent for the first ``lead_in_s`` of its identification slot.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence

import numpy as np

from service.messages import FloatArray

_EPS = 1e-9  # [s] times closer than this to a boundary count as past it


class Phase(enum.Enum):
    """Where the simulated room is in its schedule."""

    IDENTIFICATION = "identification"  # one source at a time, in order
    RUNNING = "running"  # all sources (minus their off intervals)


def _merge(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    merged: list[tuple[float, float]] = []
    for a, b in sorted(intervals):
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], b))
        elif b > a:
            merged.append((a, b))
    return merged


def _subtract(start: float, holes: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """[start, inf) minus the holes (absolute times)."""
    pieces, cursor = [], start
    for a, b in _merge(list(holes)):
        if a > cursor:
            pieces.append((cursor, a))
        cursor = max(cursor, b)
    pieces.append((cursor, math.inf))
    return pieces


class SourceSchedule:
    """On/off timing of ``n_sources`` sources; see the module docstring."""

    def __init__(
        self,
        n_sources: int,
        identification_s: float,
        off_intervals: Sequence[Sequence[tuple[float, float]]] = (),
        fade_s: float = 0.0,
        lead_in_s: float = 0.0,
    ) -> None:
        if identification_s > 0 and not 0 <= lead_in_s < identification_s:
            raise ValueError(f"lead-in {lead_in_s} s must be in [0, {identification_s}) s")
        self.n_sources = n_sources
        self.identification_s = identification_s
        self.identification_end_s = round(n_sources * identification_s, 9)
        self.fade_s = fade_s
        off = list(off_intervals) + [()] * (n_sources - len(off_intervals))
        end = self.identification_end_s
        self.on_intervals: tuple[tuple[tuple[float, float], ...], ...] = tuple(
            tuple(
                _merge(
                    (
                        [(round(k * identification_s + lead_in_s, 9),
                          round((k + 1) * identification_s, 9))]
                        if identification_s
                        else []
                    )
                    + _subtract(end, [(end + a, end + b) for a, b in off[k]])
                )
            )
            for k in range(n_sources)
        )

    def phase(self, t: float) -> Phase:
        return Phase.IDENTIFICATION if t + _EPS < self.identification_end_s else Phase.RUNNING

    def identifying(self, t: float) -> int | None:
        """Index of the source being identified at time t [s], None once identification is over."""
        if self.phase(t) is Phase.RUNNING or self.identification_s <= 0:
            return None
        return int((t + _EPS) // self.identification_s)

    def active(self, t: float) -> tuple[bool, ...]:
        """Which sources play at time t [s]."""
        return tuple(any(a <= t < b for a, b in ivs) for ivs in self.on_intervals)

    def gains(self, first_sample: int, n: int, sample_rate: int) -> FloatArray:
        """(n_sources, n) gains in [0, 1] for samples first_sample .. first_sample + n - 1."""
        t = (first_sample + np.arange(n)) / sample_rate
        out = np.zeros((self.n_sources, n))
        for k, intervals in enumerate(self.on_intervals):
            for a, b in intervals:
                out[k] = np.maximum(out[k], self._window(t, a, b))
        return out

    def _window(self, t: FloatArray, a: float, b: float) -> FloatArray:
        if self.fade_s <= 0:
            return ((t >= a) & (t < b)).astype(float)
        rise = np.ones_like(t) if a <= 0 else _ramp((t - a) / self.fade_s)
        fall = np.ones_like(t) if math.isinf(b) else _ramp((b - t) / self.fade_s)
        return rise * fall


def _ramp(x: FloatArray) -> FloatArray:
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0.0, 1.0))

"""Identification phase: each source plays alone in turn; learn its tau and spectral signature.

The learned ``Identity`` is plain data (``to_dict`` / ``from_dict``) so the daemon can keep it
in its home file and restart tracking without replaying the sources.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from service.dsp.gcc_phat import GccResult
from service.errors import AuralServoError

FloatArray = npt.NDArray[np.float64]

FORMAT_VERSION = 1


class IdentificationError(AuralServoError, ValueError):
    """The identification phase cannot produce a usable identity (no valid hop, bad data)."""


@dataclass(frozen=True)
class SourceIdentity:
    """What was learned about one source while it played alone.

    tau_s : median TDOA [s] (positive when nearer microphone 1); tau_std_s : its spread [s].
    band_power : long-term power spectrum per signature band [FS^2 per bin].
    n_hops : hops that contributed.
    """

    tau_s: float
    tau_std_s: float
    band_power: tuple[float, ...]
    n_hops: int


@dataclass(frozen=True)
class Identity:
    """Identities of all sources, in identification order, with the settings they need."""

    sources: tuple[SourceIdentity, ...]
    band_centres_hz: tuple[float, ...]
    sample_rate: int
    spacing: float

    def band_power(self) -> np.ndarray:
        """(n_sources, n_bands) float [FS^2 per bin]."""
        return np.array([s.band_power for s in self.sources], dtype=float)

    def taus(self) -> np.ndarray:
        """(n_sources,) float [s]."""
        return np.array([s.tau_s for s in self.sources], dtype=float)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON/TOML-able data."""
        return {
            "version": FORMAT_VERSION,
            "sample_rate": self.sample_rate,
            "spacing": self.spacing,
            "band_centres_hz": list(self.band_centres_hz),
            "sources": [
                {
                    "tau_s": s.tau_s,
                    "tau_std_s": s.tau_std_s,
                    "band_power": list(s.band_power),
                    "n_hops": s.n_hops,
                }
                for s in self.sources
            ],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Identity:
        """Inverse of ``to_dict``; raises IdentificationError on malformed data."""
        try:
            if int(data["version"]) != FORMAT_VERSION:
                raise IdentificationError(f"identity format {data['version']} is not supported")
            centres = tuple(float(f) for f in data["band_centres_hz"])
            sources = tuple(
                SourceIdentity(
                    float(s["tau_s"]),
                    float(s["tau_std_s"]),
                    tuple(float(p) for p in s["band_power"]),
                    int(s["n_hops"]),
                )
                for s in data["sources"]
            )
            identity = cls(sources, centres, int(data["sample_rate"]), float(data["spacing"]))
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, IdentificationError):
                raise
            raise IdentificationError(f"malformed identity data: {exc}") from exc
        for s in sources:
            values = (s.tau_s, s.tau_std_s, *s.band_power)
            if len(s.band_power) != len(centres) or not all(math.isfinite(v) for v in values):
                raise IdentificationError("identity band powers do not match its bands or are NaN")
        return identity


class IdentificationAccumulator:
    """Collects one source's hops while it plays alone; ``finish`` gives its identity."""

    def __init__(self, settle_hops: int) -> None:
        self._settle = settle_hops
        self._seen = 0
        self._peaks: list[FloatArray] = []  # each hop's, highest first
        self._power: list[np.ndarray] = []

    def add(self, result: GccResult) -> None:
        """Use one hop: its peaks (highest first) and its band powers (invalid hops skipped)."""
        if not result.valid or result.taus.size == 0:
            return
        self._seen += 1
        if self._seen <= self._settle:
            return
        self._peaks.append(np.array(result.taus, dtype=float))
        self._power.append(result.band_power)

    def finish(self, index: int, onset_tau_s: float | None = None,
               match_s: float = 0.0) -> SourceIdentity:
        """The identity of source ``index``: the median of the hops' highest peaks over the
        second half of the phase, or, given the onset TDOA [s], of each hop's peak nearest
        to it within ``match_s`` [s] (the onset TDOA itself when no hop has one: the
        detector only gives a coherent onset at the expected time). Raises
        IdentificationError without valid hops."""
        if not self._peaks:
            raise IdentificationError(  # numbered from 1, as users see sources
                f"source S{index + 1}: no usable hop during its identification"
            )
        chosen = [float(p[0]) for p in self._peaks]
        if onset_tau_s is not None:
            near = [_nearest(p, onset_tau_s) for p in self._peaks]
            matched = [t for t in near if abs(t - onset_tau_s) <= match_s]
            chosen = matched if matched else [onset_tau_s]  # no steady peak on the direct path
        taus = np.array(chosen[len(chosen) // 2 :])
        tau = float(np.median(taus))
        spread = float(1.4826 * np.median(np.abs(taus - tau)))
        power = np.mean(self._power, axis=0)
        return SourceIdentity(tau, max(spread, 1e-6), tuple(float(p) for p in power), len(taus))


def _nearest(peaks: FloatArray, tau: float) -> float:
    return float(peaks[int(np.argmin(np.abs(peaks - tau)))])


def taught_tau_star_of(
    taus: npt.ArrayLike, identity: Identity, max_jump_samples: float
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """``taught_tau_star`` against the taus identified alone in ``identity``, the jump limit
    given in samples of its rate."""
    alone = [s.tau_s for s in identity.sources]
    return taught_tau_star(taus, alone, max_jump_samples / identity.sample_rate)


def taught_tau_star(
    taus: npt.ArrayLike, alone: npt.ArrayLike, max_jump_s: float
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """tau* (n,) [s], its spread (n,) [s] and which sources jumped (n,), from the tracked taus
    (T, n) [s] of the together phase at the home and the taus (n,) [s] identified alone there.

    tau* is the median of each column (the mixture's small bias included), spread 1.4826 x the
    median absolute deviation around tau*. A median farther than ``max_jump_s`` (> 0) from the
    identified tau is not a mixture bias: the track left the source's peak for another one (a
    reflection of similar height), so that source takes its identified tau.
    """
    samples = np.asarray(taus, dtype=float)
    ident = np.asarray(alone, dtype=float)
    median = np.median(samples, axis=0)
    jumped = (np.abs(median - ident) > max_jump_s) if max_jump_s > 0 else np.zeros_like(
        median, dtype=bool)
    tau_star = np.where(jumped, ident, median)
    spread = 1.4826 * np.median(np.abs(samples - tau_star), axis=0)
    return tau_star, spread, jumped

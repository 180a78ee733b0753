"""Dry signals emitted by the simulated sources, generated block by block and deterministic.

Each generator's ``generate(n)`` returns the next ``n`` samples, shape (n,) float64, at the rate
it was made for; concatenating the blocks gives the same signal whatever the block sizes.
``level_db`` is the RMS of the dry signal in dB relative to full scale 1.0.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from service.errors import SourceError
from service.messages import FloatArray

_FROZEN = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


def _scipy_signal():  # imported on first use: scipy.signal costs ~1 s at every CLI start
    from scipy import signal

    return signal


class WhiteNoise(BaseModel):
    """Gaussian white noise."""

    model_config = _FROZEN
    kind: Literal["white"] = "white"
    level_db: float = Field(-20.0, le=0, description="RMS of the dry signal [dBFS]")
    seed_offset: int = Field(0, ge=0, description="added to the room seed for this source")


class BandNoise(BaseModel):
    """Gaussian noise through a Butterworth band-pass."""

    model_config = _FROZEN
    kind: Literal["band"] = "band"
    low_hz: float = Field(300.0, gt=0, description="lower edge [Hz]")
    high_hz: float = Field(3400.0, gt=0, description="upper edge [Hz], below Nyquist")
    order: int = Field(4, ge=1, le=10, description="Butterworth order of each edge")
    level_db: float = Field(-20.0, le=0, description="RMS of the dry signal [dBFS]")
    seed_offset: int = Field(0, ge=0, description="added to the room seed for this source")

    @model_validator(mode="after")
    def _ordered(self) -> BandNoise:
        if self.low_hz >= self.high_hz:
            raise ValueError("low_hz must be below high_hz")
        return self


class SpeechLikeNoise(BaseModel):
    """Speech-shaped noise (100 Hz high-pass, -6 dB/octave above 500 Hz) in random syllables."""

    model_config = _FROZEN
    kind: Literal["speech"] = "speech"
    syllable_s: tuple[float, float] = Field(
        (0.1, 0.3), description="range of syllable durations [s]"
    )
    pause_s: tuple[float, float] = Field((0.02, 0.25), description="range of pauses [s]")
    level_db: float = Field(-20.0, le=0, description="RMS while voiced [dBFS]")
    seed_offset: int = Field(0, ge=0, description="added to the room seed for this source")


class FileSignal(BaseModel):
    """One channel of an audio file, looped, resampled to the room's rate."""

    model_config = _FROZEN
    kind: Literal["file"] = "file"
    path: Path = Field(description="audio file (anything libsndfile reads)")
    channel: int = Field(0, ge=0, description="channel index (0-based)")
    level_db: float | None = Field(
        None, le=0, description="normalise to this RMS [dBFS]; None = keep the file's scale"
    )


SignalConfig = Annotated[
    WhiteNoise | BandNoise | SpeechLikeNoise | FileSignal, Field(discriminator="kind")
]


class SignalGenerator(Protocol):
    rms: float  # long-term RMS of the signal [full scale]

    def generate(self, n: int) -> FloatArray:
        """Next ``n`` samples, (n,) float64."""
        ...


def _gain(level_db: float) -> float:
    return 10.0 ** (level_db / 20.0)


class _FilteredNoise:
    """Gaussian noise through an optional stateful SOS filter, scaled to an RMS."""

    def __init__(self, rng: np.random.Generator, sos: FloatArray | None, rms: float) -> None:
        self._rng = rng
        self._sos = sos
        self._zi = None if sos is None else np.zeros((sos.shape[0], 2))
        self._scale = rms / (1.0 if sos is None else _sos_rms_gain(sos))
        self.rms = rms

    def generate(self, n: int) -> FloatArray:
        x = self._rng.standard_normal(n)
        if self._sos is not None:
            x, self._zi = _scipy_signal().sosfilt(self._sos, x, zi=self._zi)
        return self._scale * x


def _sos_rms_gain(sos: FloatArray) -> float:
    """RMS gain of a filter on white noise: sqrt(sum h^2) of its impulse response."""
    impulse = np.zeros(1 << 15)
    impulse[0] = 1.0
    return float(np.sqrt(np.sum(_scipy_signal().sosfilt(sos, impulse) ** 2)))


def _speech_sos(fs: int) -> FloatArray:
    high_pass = _scipy_signal().butter(2, 100.0, "highpass", fs=fs, output="sos")
    tilt = _scipy_signal().butter(1, min(500.0, 0.45 * fs), "lowpass", fs=fs, output="sos")
    return np.vstack((high_pass, tilt))


class _Syllables:
    """Speech-shaped carrier times a random raised-sine syllable envelope."""

    def __init__(self, cfg: SpeechLikeNoise, fs: int, seed: list[int]) -> None:
        carrier_rng = np.random.default_rng([*seed, cfg.seed_offset])
        self._carrier = _FilteredNoise(
            carrier_rng, _speech_sos(fs), _gain(cfg.level_db) * math.sqrt(2)
        )
        # its own generator, so the signal does not depend on the block sizes asked for
        self._cfg, self._fs = cfg, fs
        self._rng = np.random.default_rng([*seed, cfg.seed_offset, 1])
        self._envelope = np.zeros(0)
        voiced, pause = np.mean(cfg.syllable_s), np.mean(cfg.pause_s)
        self.rms = _gain(cfg.level_db) * math.sqrt(voiced / (voiced + pause))

    def _extend(self, n: int) -> None:
        parts = [self._envelope]
        total = self._envelope.size
        while total < n:
            voiced = max(1, round(self._rng.uniform(*self._cfg.syllable_s) * self._fs))
            pause = round(self._rng.uniform(*self._cfg.pause_s) * self._fs)
            shape = np.sin(np.pi * (np.arange(voiced) + 0.5) / voiced)
            parts += [shape, np.zeros(pause)]
            total += voiced + pause
        self._envelope = np.concatenate(parts)

    def generate(self, n: int) -> FloatArray:
        self._extend(n)
        env, self._envelope = self._envelope[:n], self._envelope[n:]
        return env * self._carrier.generate(n)


class _LoopedFile:
    """A file channel resampled once, then played in a loop."""

    def __init__(self, cfg: FileSignal, fs: int) -> None:
        from service.sources.audio_file import read_channels  # soundfile + soxr, when needed

        data = read_channels(cfg.path, (cfg.channel,), fs)[:, 0].astype(float)
        if data.size == 0 or not np.any(data):
            raise SourceError(f"{cfg.path}: signal file is silent or empty")
        if cfg.level_db is not None:
            data *= _gain(cfg.level_db) / np.sqrt(np.mean(data**2))
        self._data, self._pos = data, 0
        self.rms = float(np.sqrt(np.mean(data**2)))

    def generate(self, n: int) -> FloatArray:
        idx = (self._pos + np.arange(n)) % self._data.size
        self._pos = (self._pos + n) % self._data.size
        return self._data[idx]


def make_signal(
    cfg: SignalConfig, sample_rate: int, seed: int, source_index: int = 0
) -> SignalGenerator:
    """A generator for ``cfg`` at ``sample_rate`` [Hz]; random ones seeded by (seed,
    source_index, seed_offset), so that two sources with the same settings are independent."""
    if isinstance(cfg, FileSignal):
        return _LoopedFile(cfg, sample_rate)
    seed = [seed, source_index]
    rng = np.random.default_rng([*seed, cfg.seed_offset])
    if isinstance(cfg, WhiteNoise):
        return _FilteredNoise(rng, None, _gain(cfg.level_db))
    if isinstance(cfg, BandNoise):
        if cfg.high_hz >= sample_rate / 2:
            raise SourceError(f"band noise upper edge {cfg.high_hz} Hz is not below Nyquist")
        sos = _scipy_signal().butter(
            cfg.order, (cfg.low_hz, cfg.high_hz), "bandpass", fs=sample_rate, output="sos"
        )
        return _FilteredNoise(rng, sos, _gain(cfg.level_db))
    return _Syllables(cfg, sample_rate, seed)

"""Dry source signals: streaming equals one shot, levels as configured, files loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from service.errors import SourceError
from service.sources.signals import (
    BandNoise,
    FileSignal,
    SpeechLikeNoise,
    WhiteNoise,
    make_signal,
)

FS = 16000


@pytest.mark.parametrize(
    "config", [WhiteNoise(), BandNoise(low_hz=300, high_hz=3000), SpeechLikeNoise()]
)
def test_ragged_blocks_equal_one_shot_and_level_is_right(config) -> None:
    whole = make_signal(config, FS, seed=3).generate(4 * FS)
    gen = make_signal(config, FS, seed=3)
    sizes = np.random.default_rng(0).integers(1, 700, 400)
    parts, total = [], 0
    for n in sizes:
        n = int(min(n, 4 * FS - total))
        parts.append(gen.generate(n))
        total += n
        if total == 4 * FS:
            break
    np.testing.assert_allclose(np.concatenate(parts), whole, atol=1e-12)
    rms = np.sqrt(np.mean(whole**2))
    assert rms == pytest.approx(gen.rms, rel=0.15)
    assert gen.rms == pytest.approx(10 ** (config.level_db / 20), rel=0.6)


def test_band_noise_stays_in_its_band() -> None:
    x = make_signal(BandNoise(low_hz=500, high_hz=1000, order=6), FS, seed=0).generate(FS * 2)
    power = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size, 1 / FS)
    inside = power[(f > 500) & (f < 1000)].sum()
    assert inside > 0.9 * power.sum()


def test_speech_like_noise_has_pauses() -> None:
    x = make_signal(SpeechLikeNoise(), FS, seed=0).generate(FS * 4)
    frames = np.sqrt(np.mean(x[: FS * 4 // 160 * 160].reshape(-1, 160) ** 2, axis=1))
    assert np.mean(frames < 1e-6) > 0.1  # silent 10 ms frames between syllables
    assert np.mean(frames > 0.05) > 0.3


def test_file_signal_loops_and_is_resampled(tmp_path: Path) -> None:
    tone = 0.5 * np.sin(2 * np.pi * 440 * np.arange(4800) / 48000)
    sf.write(tmp_path / "tone.wav", np.column_stack((tone, -tone)), 48000, subtype="FLOAT")
    gen = make_signal(FileSignal(path=tmp_path / "tone.wav", channel=1), FS, seed=0)
    y = gen.generate(3200)
    np.testing.assert_allclose(y[:1600], y[1600:], atol=1e-7)  # 1600 samples at 16 kHz, looped
    assert y[100] == pytest.approx(-0.5 * np.sin(2 * np.pi * 440 * 100 / FS), abs=0.01)
    with pytest.raises(SourceError, match="silent or empty"):
        sf.write(tmp_path / "zero.wav", np.zeros((100, 1)), FS)
        make_signal(FileSignal(path=tmp_path / "zero.wav"), FS, seed=0)


def test_two_sources_with_the_same_settings_are_independent() -> None:
    """A TOML file that lists sources without seed offsets must not give coherent sources."""
    a = make_signal(WhiteNoise(), FS, 0, source_index=0).generate(FS)
    b = make_signal(WhiteNoise(), FS, 0, source_index=1).generate(FS)
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.05

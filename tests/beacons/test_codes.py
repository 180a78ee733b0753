"""Beacon codes: band, correlations, the looped player."""

from __future__ import annotations

import numpy as np
import pytest

from service.beacons.codes import (
    LoopedCode,
    band_taper,
    beacon_code,
    beacon_players,
    m_sequence,
    scaled_code,
)
from service.beacons.config import BeaconsConfig, CodeFamily
from service.errors import ConfigError

FS = 16000
ZC = BeaconsConfig()


def test_zadoff_chu_code_is_in_band_with_a_flat_spectrum_and_rms_one() -> None:
    code = beacon_code(2, ZC, FS)
    assert code.shape == (ZC.period_samples,)
    assert np.sqrt(np.mean(code**2)) == pytest.approx(1.0, rel=1e-12)
    magnitude = np.abs(np.fft.rfft(code))
    taper = band_taper(ZC, FS)
    assert np.max(magnitude[taper == 0]) < 1e-9 * magnitude.max()
    inner = np.flatnonzero(taper == 1)[:-200]  # the top edge bins beyond the prime are empty
    assert np.ptp(magnitude[inner]) < 1e-9 * magnitude.max()


def test_two_zadoff_chu_codes_have_a_flat_cross_spectrum_and_low_cross_correlation() -> None:
    a, b = (np.fft.rfft(beacon_code(k, ZC, FS)) for k in (0, 1))
    inner = np.flatnonzero(band_taper(ZC, FS) == 1)[:-200]
    cross = np.abs(a * np.conj(b))[inner]
    assert np.ptp(cross) < 1e-9 * cross.max()
    auto = np.fft.irfft(a * np.conj(a))
    xcorr = np.fft.irfft(a * np.conj(b))
    assert 20 * np.log10(np.max(np.abs(xcorr)) / auto[0]) < -20.0


def test_codes_are_deterministic_and_distinct() -> None:
    np.testing.assert_array_equal(beacon_code(1, ZC, FS), beacon_code(1, ZC, FS))
    assert not np.allclose(beacon_code(0, ZC, FS), beacon_code(1, ZC, FS))


@pytest.mark.parametrize(("degree", "taps"), [(9, (4,)), (10, (3,)), (11, (2,))])
def test_m_sequences_are_maximal_length(degree: int, taps: tuple[int, ...]) -> None:
    bits = m_sequence(degree, taps)
    assert bits.size == 2**degree - 1
    assert int(bits.sum()) == 2 ** (degree - 1)  # balanced: one more 1 than 0
    chips = 1.0 - 2.0 * bits
    auto = np.fft.irfft(np.abs(np.fft.rfft(chips)) ** 2, chips.size)
    np.testing.assert_allclose(auto[1:], -1.0, atol=1e-6)  # two-valued periodic correlation


@pytest.mark.parametrize(("family", "period"),
                         [(CodeFamily.GOLD, 2047), (CodeFamily.KASAMI, 1023)])
def test_binary_families_make_band_limited_codes(family: CodeFamily, period: int) -> None:
    config = BeaconsConfig(family=family, period_samples=period)
    code = beacon_code(3, config, FS)
    assert code.shape == (period,)
    assert np.sqrt(np.mean(code**2)) == pytest.approx(1.0)


def test_binary_family_refuses_a_wrong_period() -> None:
    with pytest.raises(ValueError, match="2\\^n - 1"):
        BeaconsConfig(family=CodeFamily.GOLD, period_samples=2048)


def test_too_many_codes_for_the_family_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="kasami codes of period 1023: 32 codes"):
        beacon_code(32, BeaconsConfig(family=CodeFamily.KASAMI, period_samples=1023), FS)


def test_scaled_code_has_the_level_and_refuses_clipping() -> None:
    code = scaled_code(0, ZC, FS)
    assert 20 * np.log10(np.sqrt(np.mean(code**2))) == pytest.approx(ZC.level_dbfs)
    with pytest.raises(ConfigError, match="clips"):
        scaled_code(2, BeaconsConfig(level_dbfs=-4.0), FS)  # crest factor 6.9 dB


def test_looped_code_streams_the_same_in_ragged_blocks_as_in_one_call() -> None:
    code = beacon_code(0, ZC, FS)
    one = LoopedCode(code, 0.3, 80.0).generate(10000)
    player = LoopedCode(code, 0.3, 80.0)
    rng = np.random.default_rng(1)
    parts, total = [], 0
    while total < 10000:
        n = min(int(rng.integers(1, 900)), 10000 - total)
        parts.append(player.generate(n))
        total += n
    np.testing.assert_array_equal(np.concatenate(parts), one)


def test_looped_code_with_a_true_clock_loops_the_code_from_its_phase() -> None:
    code = beacon_code(1, ZC, FS)
    played = LoopedCode(code, 0.25).generate(3 * code.size)
    expected = np.tile(np.roll(code, -code.size // 4), 3)
    assert np.max(np.abs(played - expected)) < 10 ** (-60 / 20) * np.max(np.abs(code))


def test_looped_code_with_a_fast_clock_runs_ahead() -> None:
    code = beacon_code(1, ZC, FS)
    player = LoopedCode(code, 0.0, 100.0)  # 100 ppm fast: 1.6 samples ahead after 1 s
    later = player.at(np.array([16000.0]))
    assert later == pytest.approx(LoopedCode(code).at(np.array([16001.6]))[0], abs=1e-3)


def test_beacon_players_differ_in_phase_and_clock_and_follow_the_seed() -> None:
    a = [p.generate(100) for p in beacon_players(ZC, 3, FS, seed=5)]
    b = [p.generate(100) for p in beacon_players(ZC, 3, FS, seed=5)]
    c = [p.generate(100) for p in beacon_players(ZC, 3, FS, seed=6)]
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)

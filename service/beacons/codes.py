"""The beacons' codes: one periodic, band-limited signal per source, deterministic from
(source index, ``BeaconsConfig``, sample rate).

A code is one period of ``period_samples`` samples; looped, it is a periodic signal whose
spectrum lies in ``band_hz`` with raised-cosine edges ``edge_hz`` wide. In a room the
steady-state sound at a microphone is periodic too, so the circular cross-correlation of any
period-long window with a code is that code's room impulse response (folded modulo the
period) seen through the code's autocorrelation, plus the other codes' cross-correlations.

Families (``CodeFamily``):

- ``zadoff_chu``: the band's DFT bins carry Zadoff-Chu phases of root ``index + 1`` over a
  prime number of bins. Inside the band the autocorrelation is the band's own kernel and two
  roots' cross-spectrum has constant magnitude: their cross-correlation is spread evenly over
  the period, the least peak any family of that band and period can have. In time each code
  is a chirp sweeping the band ``index + 1`` times per period (a low crest factor).
- ``gold`` / ``kasami``: binary sequences (+-1 chips at the sample rate) from maximal-length
  shift registers, then band-limited by the same taper (which spoils part of their binary
  correlation properties; ``aural-servo bench beacons-codes`` measures it).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from service.beacons.config import BeaconsConfig, CodeFamily
from service.errors import ConfigError

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

# Preferred pairs of primitive polynomials (Gold), and primitive polynomials (Kasami), by
# degree n: the exponents of x^n + ... + 1 between n and 0.
GOLD_PAIRS: dict[int, tuple[tuple[int, ...], tuple[int, ...]]] = {
    9: ((4,), (6, 4, 3)),
    11: ((2,), (8, 5, 2)),
}
KASAMI_POLYNOMIALS: dict[int, tuple[int, ...]] = {10: (3,), 12: (6, 4, 1)}


def band_taper(config: BeaconsConfig, sample_rate: int) -> FloatArray:
    """(period // 2 + 1,) amplitude weights of the code's DFT bins in [0, 1]: 1 inside the
    band, raised-cosine edges ``edge_hz`` wide inside it, 0 outside."""
    period = config.period_samples
    config.check_rate(sample_rate)
    freqs = np.arange(period // 2 + 1) * sample_rate / period
    low, high = config.band_hz
    edge = config.edge_hz
    rise = np.clip((freqs - low) / edge, 0.0, 1.0)
    fall = np.clip((high - freqs) / edge, 0.0, 1.0)
    return (0.5 - 0.5 * np.cos(np.pi * rise)) * (0.5 - 0.5 * np.cos(np.pi * fall))


def code_spectrum(index: int, config: BeaconsConfig, sample_rate: int) -> ComplexArray:
    """(period // 2 + 1,) rfft of source ``index``'s code (``beacon_code``)."""
    return np.fft.rfft(beacon_code(index, config, sample_rate))


def beacon_code(index: int, config: BeaconsConfig, sample_rate: int) -> FloatArray:
    """(period_samples,) one period of source ``index``'s code (0-based), RMS 1 [full scale
    before ``level_dbfs``]. ConfigError when the family has no such index or period."""
    if index < 0:
        raise ConfigError(f"beacon index must be >= 0, got {index}")
    taper = band_taper(config, sample_rate)
    period = config.period_samples
    if config.family is CodeFamily.ZADOFF_CHU:
        spectrum = _zadoff_chu_bins(index, taper)
    else:
        spectrum = np.fft.rfft(_binary_code(index, config) * 1.0) * taper
    code = np.fft.irfft(spectrum, period)
    return code / np.sqrt(np.mean(code**2))


def _zadoff_chu_bins(index: int, taper: FloatArray) -> ComplexArray:
    """The band's bins (taper > 0) with the Zadoff-Chu phases of root ``index + 1`` over the
    largest prime number of them (the rest of the band, at its top edge, left empty)."""
    inside = np.flatnonzero(taper > 0)
    length = _largest_prime_at_most(inside.size)
    root = index + 1
    if root >= length:
        raise ConfigError(f"zadoff_chu: {length} band bins allow {length - 1} codes, not "
                          f"{index + 1}: widen beacons.band_hz or lengthen period_samples")
    q = np.arange(length, dtype=np.float64)
    phase = -np.pi * root * q * (q + 1) / length
    spectrum = np.zeros(taper.size, dtype=np.complex128)
    bins = inside[:length]
    spectrum[bins] = taper[bins] * np.exp(1j * phase)
    return spectrum


def _largest_prime_at_most(n: int) -> int:
    for candidate in range(n, 1, -1):
        if all(candidate % d for d in range(2, int(candidate**0.5) + 1)):
            return candidate
    raise ConfigError("beacons.band_hz holds fewer than 3 DFT bins of the period")


def _binary_code(index: int, config: BeaconsConfig) -> FloatArray:
    """(2^n - 1,) +-1 chips of Gold or small-Kasami sequence ``index``."""
    degree = (config.period_samples + 1).bit_length() - 1
    if config.family is CodeFamily.GOLD:
        if degree not in GOLD_PAIRS:
            raise ConfigError(f"gold codes have periods {_periods(GOLD_PAIRS)}, not "
                              f"{config.period_samples}")
        first, second = (m_sequence(degree, taps) for taps in GOLD_PAIRS[degree])
        members = 2**degree + 1
        if index >= members:
            raise ConfigError(f"gold codes of period {config.period_samples}: {members} codes")
        bits = first if index == 0 else second if index == 1 else \
            first ^ np.roll(second, index - 2)
    else:
        if degree not in KASAMI_POLYNOMIALS:
            raise ConfigError(f"kasami codes have periods {_periods(KASAMI_POLYNOMIALS)}, not "
                              f"{config.period_samples}")
        long = m_sequence(degree, KASAMI_POLYNOMIALS[degree])
        short = long[((2 ** (degree // 2) + 1) * np.arange(long.size)) % long.size]
        members = 2 ** (degree // 2)
        if index >= members:
            raise ConfigError(f"kasami codes of period {config.period_samples}: {members} codes")
        bits = long if index == 0 else long ^ np.roll(short, index - 1)
    return 1.0 - 2.0 * bits


def _periods(table: dict[int, object]) -> str:
    return " or ".join(str(2**n - 1) for n in table)


def m_sequence(degree: int, taps: tuple[int, ...]) -> npt.NDArray[np.uint8]:
    """(2^degree - 1,) bits of the maximal-length sequence of x^degree + sum x^taps + 1:
    s[i + degree] = s[i] xor s[i + t] for each t in taps, from s[0:degree] = 1 0 ... 0."""
    length = 2**degree - 1
    bits = np.zeros(length + degree, dtype=np.uint8)
    bits[0] = 1
    for i in range(length):
        value = bits[i]
        for t in taps:
            value ^= bits[i + t]
        bits[i + degree] = value
    return bits[:length]


def scaled_code(index: int, config: BeaconsConfig, sample_rate: int) -> FloatArray:
    """(period_samples,) source ``index``'s code at ``level_dbfs`` RMS [full scale]; ConfigError
    if its peak would clip."""
    code = beacon_code(index, config, sample_rate) * 10.0 ** (config.level_dbfs / 20.0)
    peak = float(np.max(np.abs(code)))
    if peak >= 1.0:
        crest_db = 20 * np.log10(peak) - config.level_dbfs
        raise ConfigError(
            f"beacons.level_dbfs {config.level_dbfs:g} dBFS clips source {index + 1}'s code "
            f"(crest factor {crest_db:.1f} dB): lower it below {-crest_db:.1f} dBFS"
        )
    return code


UPSAMPLE = 32  # the looped code's interpolation table: 32 points per sample


class LoopedCode:
    """A player looping ``code`` (one period, (period,) [full scale]) from ``phase`` [periods,
    0-1], its clock ``clock_ppm`` [ppm] fast: ``at(positions)`` and ``generate(n)`` give the
    played signal (n,) float64, ``generate`` block by block (concatenated blocks equal one
    call). Fractional positions come from the periodic code upsampled ``UPSAMPLE`` times
    (band-limited interpolation), linearly interpolated between table points (errors ~75 dB
    below the code)."""

    def __init__(self, code: FloatArray, phase: float = 0.0, clock_ppm: float = 0.0) -> None:
        self.period = int(code.size)
        self._table = np.fft.irfft(np.fft.rfft(code), self.period * UPSAMPLE) * UPSAMPLE
        self._offset = float(phase) * self.period
        self._rate = 1.0 + float(clock_ppm) * 1e-6
        self._next = 0
        self.rms = float(np.sqrt(np.mean(code**2)))

    def at(self, times: FloatArray) -> FloatArray:
        """The played signal at ``times`` [samples of the listener's clock from the start]."""
        x = np.mod((self._rate * times + self._offset) * UPSAMPLE, self._table.size)
        i = np.floor(x).astype(np.int64)
        frac = x - i
        return self._table[i] * (1 - frac) + self._table[(i + 1) % self._table.size] * frac

    def generate(self, n: int) -> FloatArray:
        """The next ``n`` samples (n,) float64."""
        out = self.at(self._next + np.arange(n, dtype=np.float64))
        self._next += n
        return out


MAX_CLOCK_PPM = 100.0  # players' clock error drawn by ``beacon_players`` [ppm]


def beacon_players(config: BeaconsConfig, n_sources: int, sample_rate: int,
                   seed: int) -> list[LoopedCode]:
    """Unsynchronised players of codes 0 .. n_sources - 1 at ``level_dbfs``: each from a
    random phase, its clock up to ``MAX_CLOCK_PPM`` off, both drawn from ``seed``."""
    rng = np.random.default_rng([seed, 0xBEAC])
    return [LoopedCode(scaled_code(k, config, sample_rate), rng.uniform(0, 1),
                       rng.uniform(-MAX_CLOCK_PPM, MAX_CLOCK_PPM)) for k in range(n_sources)]


"""Beacon front-end: matched filters per code and microphone -> direct-path TDOA per source.

Typical use (the same per-hop contract as ``service.tracking.TdoaTracker``)::

    front = BeaconFrontEnd.from_service_config(config)   # config.beacons.enabled
    for block in stream:
        for tracks in front.push(block, tau_rate):        # service.messages.TdoaTracks
            use(tracks)

Per hop the latest code period of both microphones is transformed once; for each code the
spectrum times the code's conjugate spectrum (and a Hann weight over the band, whose kernel's
sidelobes are ~32 dB down, below the first-path threshold) is transformed back into the
analytic impulse response of that source at that microphone, folded modulo the period.
``arrivals.pair_arrivals`` finds the direct paths and their TDOA. A source's identity is its
code: there is no identification phase and no association.

Coherent integration is one period T (2048 samples = 128 ms at 16 kHz). The players'
clocks (+-100 ppm) and the robot's motion (730 ppm at 0.25 m/s) stretch the code by e <=
~830 ppm, which smears each arrival by e T; with the 6.5 kHz band B, B T e = 0.69 < 1 (the
smear, 106 us, stays within the kernel's 150 us main lobe). It is the same at both
microphones, so the TDOA, a difference, keeps it out. Each hop's estimate refers to the
middle of its window, T / 2 before ``TdoaTracks.sample_index``.

A source is TRACKING in a hop where both microphones hear its code and their first arrivals
are one path; its TDOA moves from the last hop's (moved at the rate ``tau_rate``, when given,
else at the rate it estimates itself) by ``tau_smoothing`` of the difference when that is
within a sample (the same path: an alpha-beta filter, critically damped), else jumps to the
new one. Otherwise it coasts on its last TDOA at that rate with confidence 0, and is LOST
after ``lost_after_s``. Confidence rises from 0 at
``first_path_snr_db`` to 1 at ``full_confidence_snr_db`` of the weaker microphone's first-path
SNR. A sound that is no code (a talker, a fan) only raises the noise floor.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import scipy.fft

from service.beacons.arrivals import (
    HEARD,
    average_power,
    pair_arrivals,
    predict_lags,
    strong_taps,
    subtract_cross_talk,
    update_tracks,
    warm_up,
)
from service.beacons.codes import code_spectrum
from service.beacons.config import BeaconsConfig
from service.config import ServiceConfig
from service.dsp.ring_buffer import RingBuffer
from service.errors import ConfigError
from service.geometry import SPEED_OF_SOUND, MicPair
from service.messages import AudioBlock, SourceTdoa, TdoaTracks, TrackState
from service.tracking.config import TdoaConfig

FloatArray = npt.NDArray[np.float64]


def receiver_weights(config: BeaconsConfig, sample_rate: int) -> FloatArray:
    """(period // 2 + 1,) Hann weight over ``band_hz`` applied to the matched filter [1]."""
    period = config.period_samples
    freqs = np.arange(period // 2 + 1) * sample_rate / period
    low, high = config.band_hz
    u = (freqs - low) / (high - low)
    return np.where((u > 0) & (u < 1), 0.5 - 0.5 * np.cos(2 * np.pi * u), 0.0)


class BeaconFrontEnd:
    """Matched filters for ``n_sources`` beacon codes (``beacons``), microphones ``spacing``
    [m] apart, audio at ``sample_rate`` [Hz]. It reports on the TDOA tracker's hop grid
    (``tdoa.gcc``: a hop ends at first + frame_length + k hop), from the first hop end with a
    whole code period buffered; ``config`` is that TDOA section, as the tracker's is, so that
    ``HopSegments.of`` cuts blocks on it. Outputs are in source order (source k plays code k).
    """

    def __init__(self, beacons: BeaconsConfig, tdoa: TdoaConfig, n_sources: int,
                 spacing: float, sample_rate: int,
                 speed_of_sound: float = SPEED_OF_SOUND) -> None:
        if n_sources < 1:
            raise ConfigError(f"n_sources must be >= 1, got {n_sources}")
        beacons.check_rate(sample_rate)
        self.config = tdoa
        self.beacons = beacons
        self.n_sources = int(n_sources)
        self.sample_rate = int(sample_rate)
        self.hop = int(tdoa.gcc.hop)
        self.frame_length = beacons.period_samples  # the analysis window [samples]
        self.mics = MicPair(float(spacing), float(speed_of_sound))
        period = self.frame_length
        weights = receiver_weights(beacons, sample_rate)
        band = np.flatnonzero(weights > 0)
        self._band = slice(int(band[0]), int(band[-1]) + 1)
        filters = np.array([np.conj(code_spectrum(k, beacons, sample_rate))[self._band]
                            for k in range(self.n_sources)]) * weights[self._band]
        kernel = np.abs(filters[0] * code_spectrum(0, beacons, sample_rate)[self._band])
        self._f_c = float(np.sum(kernel * band) / np.sum(kernel)) / period  # cycles / sample
        self._filters = (filters / np.sqrt(np.sum(kernel))).astype(np.complex64)
        self._spectra = np.zeros((2, self.n_sources, period), dtype=np.complex64)
        self._cross = self._cross_spectra(beacons, sample_rate)
        self._cancel_ratio = 10 ** ((beacons.cancel_above_db or 0.0) / 10)
        self._cancel_within = 10 ** (-beacons.cancel_within_db / 10)
        self._taps = np.zeros_like(self._spectra)
        self._cleaned = np.zeros((2, self.n_sources, band.size), dtype=np.complex64)
        self._power = np.zeros((2, self.n_sources, period))  # this hop's average
        self._average = np.zeros_like(self._power)  # the last hop's
        hop_s = self.hop / sample_rate
        memory = beacons.power_memory_s
        self._alpha = 1.0 if memory == 0 else 1.0 - math.exp(-hop_s / memory)
        self._tau = np.zeros(self.n_sources)
        self._snr = np.zeros(self.n_sources)
        self._status = np.zeros(self.n_sources, dtype=np.int64)
        # each code's direct path per microphone [samples, circular]: where it was found last,
        # its drift per hop beyond the hop's own shift, hops since, and this hop's (NaN: none)
        self._found = np.full((2, self.n_sources), np.nan)
        self._drift = np.zeros((2, self.n_sources))
        self._since = np.zeros(self.n_sources, dtype=np.int64)
        self._predicted = np.full((2, self.n_sources), np.nan)
        self._lags = np.full((2, self.n_sources), np.nan)
        self._gate = round(beacons.gate_s * sample_rate)
        self._gate_hops = math.floor(beacons.gate_hold_s * sample_rate / self.hop)
        self._search_back = round(beacons.search_back_s * sample_rate)
        self._noise_len = round(beacons.noise_window_s * sample_rate)
        self._max_lag = (self.mics.max_tau + beacons.arrival_tolerance_s) * sample_rate
        self._ring = RingBuffer(period + self.hop)
        self._stream_start: int | None = None
        grid = tdoa.gcc.frame_length  # the first hop end of the grid, then every hop
        self._next_end = grid + max(0, math.ceil((period - grid) / self.hop)) * self.hop
        self._last_tau = np.zeros(self.n_sources)  # [s]
        self._last_heard = np.full(self.n_sources, -np.inf)  # [s] stream time
        self._ever_heard = np.zeros(self.n_sources, dtype=bool)
        self._heard_last = np.zeros(self.n_sources, dtype=bool)  # in the last hop
        self._rate = np.zeros(self.n_sources)  # each TDOA's rate, estimated [s/s]
        self._last_time: float | None = None
        warm_up()

    def _cross_spectra(self, beacons: BeaconsConfig,
                       sample_rate: int) -> npt.NDArray[np.complex64] | None:
        """(n_codes, n_codes, n_band) C_j conj(C_k) / |C_j|^2 off the diagonal, 0 on it and
        where code j has no energy: code j's matched-filter output, times this, is its cross
        talk in code k's; None when cancellation is off or there is one code."""
        if beacons.cancel_above_db is None or self.n_sources < 2:
            return None
        codes = np.array([code_spectrum(k, beacons, sample_rate)[self._band]
                          for k in range(self.n_sources)])
        energy = np.abs(codes) ** 2
        live = energy > 1e-9 * energy.max()
        own = np.where(live, codes / np.where(live, energy, 1.0), 0.0)
        cross = own[:, None, :] * np.conj(codes)[None, :, :]
        cross[np.arange(self.n_sources), np.arange(self.n_sources)] = 0.0
        return cross.astype(np.complex64)

    @classmethod
    def from_service_config(cls, config: ServiceConfig) -> BeaconFrontEnd:
        """The front-end for a service configuration's sources, microphones and hop."""
        mics = config.microphones
        return cls(config.beacons, config.tdoa, config.source_count(), mics.spacing_m,
                   config.source.sample_rate, mics.speed_of_sound)

    # ----------------------------------------------------------------- streaming
    def push(self, block: AudioBlock, tau_rate: npt.ArrayLike | None = None) -> list[TdoaTracks]:
        """Feed one block; one TdoaTracks per hop completed inside it.

        tau_rate : (n_sources,) predicted d tau/dt [s/s] (non-finite entries count as 0), or
            None: the front-end's own rate estimates. It moves the TDOAs between hops;
            detection does not use it.
        """
        samples = np.asarray(block.samples)
        if samples.ndim != 2 or samples.shape[1] != 2:
            raise ConfigError(f"audio block must be (n, 2), got {samples.shape}")
        if int(block.sample_rate) != self.sample_rate:
            raise ConfigError(
                f"block at {block.sample_rate} Hz, front-end at {self.sample_rate} Hz")
        rate = None
        if tau_rate is not None:
            rate = np.asarray(tau_rate, dtype=float).reshape(-1)
            if rate.size != self.n_sources:
                raise ConfigError(f"tau_rate must have {self.n_sources} entries, got {rate.size}")
            rate = np.where(np.isfinite(rate), rate, 0.0)
        if self._stream_start is None:
            self._stream_start = int(block.first_sample)
        out: list[TdoaTracks] = []
        gap = int(block.first_sample) - (self._stream_start + self._ring.total_written)
        if gap > 0:  # a gap in the stream: silence
            self._feed(None, gap, rate, out)
        skip = max(0, -gap)
        if skip < samples.shape[0]:
            self._feed(samples[skip:], samples.shape[0] - skip, rate, out)
        return out

    def hop_within(self, frames: int) -> bool:
        """Whether ``frames`` more samples complete a hop."""
        return self._next_end - self._ring.total_written <= frames

    def warm(self) -> None:
        """The last hop's analysis again on the data it left, changing no tracked state: the
        next hop finds its code and data in the caches (``PipelineRunner``)."""
        if self._ring.total_written >= self.frame_length:
            self._analyse(commit=False)

    def _feed(self, samples: np.ndarray | None, n: int, rate: FloatArray | None,
              out: list[TdoaTracks]) -> None:
        start = self._stream_start or 0
        for end in self._ring.write_by_hops(samples, n, self._next_end, self.hop):
            out.append(self._hop(start + end - 1, rate))
            self._next_end = end + self.hop

    def _analyse(self, commit: bool = True) -> None:
        """Taus [samples], SNRs and statuses of the ring's latest period, into the buffers;
        the power average moves on to this hop when ``commit``."""
        window = self._ring.latest(self.frame_length)
        spectra = scipy.fft.rfft(window, axis=0, workers=1)[self._band].T  # (2, n_band)
        self._spectra[:, :, self._band] = spectra[:, None, :] * self._filters[None, :, :]
        responses = scipy.fft.ifft(self._spectra, axis=-1, workers=1, overwrite_x=False)
        cfg = self.beacons
        if self._cross is not None:
            responses = self._cancelled(responses)
        average_power(responses, self._average, self.hop, self._alpha, self._power)
        predict_lags(self._found, self._drift, self._since, self.hop, self._gate_hops,
                     self.frame_length, self._predicted)
        pair_arrivals(
            responses, self._search_back, self._noise_len,
            10 ** (cfg.first_path_snr_db / 10), 10 ** (cfg.first_path_relative_db / 10),
            10 ** (cfg.detection_snr_db / 10), math.floor(self._max_lag),
            10 ** (cfg.pair_balance_db / 10), self._f_c,
            self._power, self._predicted, self._gate, 10 ** (cfg.gate_snr_db / 10),
            self._lags, self._tau, self._snr, self._status,
        )
        if commit:
            self._average, self._power = self._power, self._average
            update_tracks(self._lags, self._predicted, self._found, self._drift, self._since,
                          cfg.tau_smoothing, self.frame_length)

    def _cancelled(self, responses: npt.NDArray[np.complex64]) -> npt.NDArray[np.complex64]:
        """The responses (2, n_codes, period) with the other codes' strong arrivals' cross
        talk taken out of the matched filters' spectra (``self._spectra``, changed): each
        code's taps ``cancel_above_db`` over its mean power and within ``cancel_within_db`` of
        its peak (``strong_taps``), mapped into every other code's matched filter by the
        codes' cross-spectra (``subtract_cross_talk``)."""
        assert self._cross is not None
        band = self._band
        strong_taps(responses, self._cancel_ratio, self._cancel_within, self._taps)
        taps = scipy.fft.fft(self._taps, axis=-1, workers=1)[:, :, band]
        matched = np.ascontiguousarray(self._spectra[:, :, band])
        subtract_cross_talk(matched, np.ascontiguousarray(taps), self._cross, self._cleaned)
        self._spectra[:, :, band] = self._cleaned
        return scipy.fft.ifft(self._spectra, axis=-1, workers=1)

    def _hop(self, sample_index: int, given: FloatArray | None) -> TdoaTracks:
        time_s = sample_index / self.sample_rate
        dt = 0.0 if self._last_time is None else time_s - self._last_time
        self._last_time = time_s
        self._analyse()
        cfg = self.beacons
        fs = self.sample_rate
        rate = self._rate if given is None else given  # [s/s]
        gain = cfg.tau_smoothing
        rate_gain = gain**2 / (2.0 - gain)  # alpha-beta filter, critically damped
        limit = self.mics.max_tau
        span = cfg.full_confidence_snr_db - cfg.first_path_snr_db
        # std of one microphone's arrival from its carrier phase [s]: 1 / (2 pi f sqrt(2 SNR))
        carrier_hz = self._f_c * fs
        sources = []
        for k in range(self.n_sources):
            if self._status[k] == HEARD:
                snr = float(self._snr[k])
                tau = min(max(float(self._tau[k]) / fs, -limit), limit)
                predicted = self._last_tau[k] + float(rate[k]) * dt
                residual = tau - predicted
                if self._heard_last[k] and abs(residual) <= 1.0 / fs and dt > 0:  # same path
                    tau = predicted + gain * residual
                    self._rate[k] += rate_gain * residual / dt
                else:
                    self._rate[k] = 0.0
                self._last_tau[k], self._last_heard[k] = tau, time_s
                self._heard_last[k] = True
                self._ever_heard[k] = True
                snr_db = 10 * math.log10(snr)
                confidence = min(1.0, max(0.0, (snr_db - cfg.first_path_snr_db) / span))
                std = math.sqrt(2.0) / (2 * math.pi * carrier_hz * math.sqrt(2 * snr))
                sources.append(SourceTdoa(tau, std, confidence, TrackState.TRACKING))
                continue
            self._heard_last[k] = False
            silent_s = time_s - self._last_heard[k]
            lost = not self._ever_heard[k] or silent_s > cfg.lost_after_s
            if not lost:
                moved = self._last_tau[k] + float(rate[k]) * dt
                self._last_tau[k] = min(max(moved, -limit), limit)
            std = limit if lost else 1.0 / fs + abs(float(rate[k])) * silent_s
            state = TrackState.LOST if lost else TrackState.COASTING
            sources.append(SourceTdoa(float(self._last_tau[k]), std, 0.0, state))
        return TdoaTracks(sample_index, time_s, tuple(sources))

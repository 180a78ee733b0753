"""GCC-PHAT front-end: windowed FFT per hop, recursively averaged cross-spectrum, multi-peak TDOA.

Sign convention (the one of ``service.geometry``): with x1 the signal of microphone 1 (column 0)
and x2 that of microphone 2 (column 1), the cross-spectrum is G = X2 conj(X1) and the
correlation R(tau) = mean_k Re(G_k exp(j w_k tau)) peaks at tau = t2 - t1, positive when the
source is nearer microphone 1 (it reaches microphone 1 first).

Peaks are searched on a coarse lag grid (|tau| <= d/c + margin) by products with a
precomputed cos/sin basis restricted to the band (its rows for the lags >= 0 only: at -tau the
sines change sign, ``compiled.lag_curve``), then refined by two Newton steps on the exact
continuous correlation (PHAT) or by a parabola (NONLIN). A peak's height is R at the refined lag,
in [-1, 1] (1 = one perfectly coherent source), and its band coherence is the same sum restricted
to each signature band: the spectral fingerprint of whatever produced the peak.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from service.dsp.compiled import lag_curve, phat_average, refine_peaks, warm_up
from service.dsp.config import GccPhatConfig, LagCurveMethod, Weighting
from service.dsp.fft import FftBackend, FftLagCurve, StereoSpectra, fft_curve_refusal
from service.dsp.joint import JointRefiner, JointTables
from service.dsp.lobe import band_starts, lag_basis, lobe_tables
from service.dsp.peaks import PeakTables, SubGridLobe, pick_clean, pick_maxima
from service.dsp.ring_buffer import RingBuffer
from service.dsp.ring_check import ABSURD_VARIANCE, CheckLimits, check_and_window
from service.errors import ConfigError

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]


class FrameCheck(enum.Enum):
    """Why a frame may not give an estimate."""

    OK = "ok"
    NON_FINITE = "non_finite"  # NaN or Inf somewhere in the frame
    SILENT = "silent"  # a channel with (mean-removed) RMS below the floor: silence or DC
    CLIPPED = "clipped"  # too many samples at full scale


# ``ring_check``'s verdict codes as checks (its OK, NON_FINITE, SILENT, CLIPPED)
VERDICTS = (FrameCheck.OK, FrameCheck.NON_FINITE, FrameCheck.SILENT, FrameCheck.CLIPPED)
_NO_WINDOW = np.zeros(1, dtype=np.float32)  # check_frame windows nothing
_NO_FRAME = np.zeros((2, 1), dtype=np.float32)


def check_frame(frame: npt.NDArray[np.float32], config: GccPhatConfig) -> FrameCheck:
    """Classify one analysis window (n, 2) or channel-major (2, n) float [FS] as usable or not:
    ``ring_check.check_and_window``'s rules (one compiled pass) on the window as a ring of n
    frames, the same verdicts as the tracker's hops."""
    rows = frame.T if frame.shape[0] <= frame.shape[-1] else frame  # (n, 2)
    rows = np.ascontiguousarray(rows, dtype=np.float32)
    limits = CheckLimits.of(config)
    n = rows.shape[0]
    code = check_and_window(rows, 0, n, limits.clip_level, limits.silence_var,
                            limits.max_clipped(n), ABSURD_VARIANCE, _NO_WINDOW, _NO_FRAME, False)
    return VERDICTS[code]


@dataclass(frozen=True)
class GccResult:
    """Peaks of one hop's (averaged) generalised cross-correlation.

    taus : (k,) float [s], highest peak first, positive when the source is nearer microphone 1.
    heights : (k,) float, correlation at each peak in [-1, 1].
    band_coherence : (k, n_bands) float, correlation at each peak restricted to each band.
    band_power : (n_bands,) float, mean power per band of this frame [FS^2 per bin].
    lag_s : age of the estimate relative to the last sample (window centre plus averaging
        memory) [s]; a tau moving at rate r is seen as tau - r lag_s.
    check : why the frame gave no estimate (k = 0), or OK.
    cleaned : the peaks were picked with each higher peak's lobe removed (no sidelobes).
    """

    taus: FloatArray
    heights: FloatArray
    band_coherence: FloatArray
    band_power: FloatArray
    lag_s: float
    check: FrameCheck
    cleaned: bool = False  # peaks picked with the sidelobes of the higher ones removed

    @property
    def valid(self) -> bool:
        return self.check is FrameCheck.OK


class GccPhat:
    """Streaming GCC front-end for one microphone pair; one ``process`` call per hop.

    sample_rate [Hz]; max_tau = d/c [s]; band_hz overrides ``config.band_hz`` (band-coded
    sources use one instance per band on shared spectra, see ``spectra``).
    """

    def __init__(
        self,
        config: GccPhatConfig,
        sample_rate: int,
        max_tau: float,
        band_hz: tuple[float, float] | None = None,
    ) -> None:
        if sample_rate <= 0 or not max_tau > 0:
            raise ConfigError(f"sample_rate and max_tau must be positive: {sample_rate}, {max_tau}")
        self.config = config
        self.sample_rate = int(sample_rate)
        self.max_tau = float(max_tau)
        n = config.frame_length
        self.window = np.hanning(n + 1)[:n].astype(np.float32)  # periodic Hann
        freqs = np.fft.rfftfreq(n, 1.0 / sample_rate)
        low, high = band_hz if band_hz is not None else config.band_hz
        sel = np.nonzero((freqs >= max(low, 1e-9)) & (freqs <= min(high, sample_rate / 2)))[0]
        if sel.size < 4:
            raise ConfigError(f"band {low}-{high} Hz holds fewer than 4 FFT bins")
        self._sel = slice(int(sel[0]), int(sel[-1]) + 1)  # the band is contiguous
        self._omega = 2.0 * np.pi * freqs[sel]
        self._edges = band_starts(sel.size, config.signature_bands)
        self._counts = np.diff(np.append(self._edges, sel.size))
        self._band_scale = sel.size / self._counts  # mean over a band's bins, times n
        step = config.grid_step_samples / sample_rate
        reach = max_tau + config.margin_samples / sample_rate
        half = int(np.ceil(reach / step))
        self.lags = np.arange(-half, half + 1) * step
        self._half_basis = lag_basis(self.lags[half:], self._omega)  # lags >= 0
        self._spectra = StereoSpectra(self.window, config.fft_backend)
        self._fft_curve = self._make_fft_curve(int(sel[0]), half + 1)
        if config.weighting is Weighting.NONLIN:
            basis = lag_basis(self.lags, self._omega) * np.float32(sel.size)
            self._cos = np.ascontiguousarray(basis[:, 0::2])
            self._msin = np.ascontiguousarray(basis[:, 1::2])
        self._reach = reach
        kx, kv, kd = lobe_tables(self._omega, reach)
        k2 = -float(np.mean(self._omega**2))  # K''(0)
        self._joint = JointRefiner(kx, kv, kd, k2, reach, self.sample_rate)
        self._alpha = 10.0 / (max_tau * sample_rate)
        self._min_sep = config.min_peak_separation_samples / config.grid_step_samples
        self._block_reach = int(np.ceil(self._min_sep)) - 1
        self._clean = config.clean_sidelobes and config.weighting is Weighting.PHAT
        offsets = np.arange(-(self.lags.size - 1), self.lags.size) * (self.lags[1] - self.lags[0])
        self._grid_lobe = np.interp(offsets, kx, kv)  # K(m step), m = -(L-1)..L-1
        self._step = float(self.lags[1] - self.lags[0])
        self._subgrid = SubGridLobe(kx, kv, self._step, config.clean_subgrid_height)
        warm_up()  # compiled (or loaded) here, not at the first hop of a real-time loop
        self._gv = np.empty(2 * sel.size, dtype=np.float32)
        self._avg: npt.NDArray[np.complex64] | None = None
        self._auto: npt.NDArray[np.float32] | None = None
        self._age = 0.0

    @property
    def n_bands(self) -> int:
        return int(self._edges.size)

    def band_centres_hz(self) -> FloatArray:
        """(n_bands,) centre frequency of each signature band [Hz]."""
        f = self._omega / (2 * np.pi)
        ends = np.append(self._edges[1:], f.size)
        return np.array([f[a:b].mean() for a, b in zip(self._edges, ends, strict=True)])

    def reset(self) -> None:
        """Forget the averaged cross-spectrum (after a gap or a change of scene)."""
        self._avg = None
        self._auto = None
        self._age = 0.0

    @property
    def fft_backend(self) -> FftBackend:
        """The FFT library in use (AUTO resolved)."""
        return self._spectra.backend

    @property
    def curve_by_fft(self) -> bool:
        """Whether the lag curve is one inverse FFT (else products with the lag basis)."""
        return self._fft_curve is not None

    def spectra(self, frame: npt.NDArray[np.float32]) -> npt.NDArray[np.complex64]:
        """(2, n_fft/2 + 1) complex64 spectra of the windowed frame (n_fft, 2) float32 [FS],
        row 0 = microphone 1; a buffer of this object, valid until the next call."""
        return self._spectra(frame)

    def spectra_of_ring(self, ring: RingBuffer) -> npt.NDArray[np.complex64]:
        """``spectra`` of the ring's latest frame_length frames, windowed straight from the
        ring (no copy of the frame first); the same buffer and values."""
        ring.window_latest(self.window, self._spectra.input)
        return self._spectra.transform()

    @property
    def fft_input(self) -> npt.NDArray[np.float32]:
        """(2, frame_length) float32: the windowed frame that ``transform`` reads."""
        return self._spectra.input

    def transform(self) -> npt.NDArray[np.complex64]:
        """``spectra`` of the frame ``fft_input`` holds (the same buffer)."""
        return self._spectra.transform()

    @property
    def band_start(self) -> int:
        """The FFT bin of the band's first bin."""
        return self._sel.start

    def forgetting_for(self, tau_rate: float | None) -> float:
        """Forgetting factor for an expected |tau_dot| [s/s] (None: the configured one)."""
        cfg = self.config
        if tau_rate is None or not math.isfinite(tau_rate):
            return cfg.forgetting
        hop_s = cfg.hop / self.sample_rate
        lam = 1.0 - abs(tau_rate) * hop_s / cfg.smear_budget_s
        return float(min(cfg.forgetting, max(cfg.min_forgetting, lam)))

    def process(
        self, frame: npt.NDArray[np.float32], tau_rate: float | None = None
    ) -> GccResult:
        """Check, transform and analyse one window (frame_length, 2) float32 [FS]."""
        check = check_frame(frame, self.config)
        if check is not FrameCheck.OK:
            return self.empty(check)
        return self.process_spectra(self._spectra(frame), tau_rate)

    def empty(self, check: FrameCheck) -> GccResult:
        """The result of a hop that gives no estimate."""
        nb = self.n_bands
        return GccResult(
            np.zeros(0), np.zeros(0), np.zeros((0, nb)), np.zeros(nb), self.lag_s(), check
        )

    def lag_s(self) -> float:
        """Current age of the averaged estimate [s]."""
        return (self._age + self.config.frame_length / 2.0) / self.sample_rate

    def process_spectra(
        self,
        spec: ComplexArray,
        tau_rate: float | None = None,
        measure_power: bool = False,
        with_bands: bool = True,
    ) -> GccResult:
        """Analyse spectra (2, n_bins) of a valid frame: average, weight, find and refine peaks.

        tau_rate : expected |tau_dot| [s/s] of the fastest source, sets the forgetting factor.
        measure_power : also fill ``band_power`` (needed while identifying a source).
        with_bands : also fill ``band_coherence`` (zeros otherwise; the signatures need it).
        """
        lam, first = self.advance(tau_rate)
        avg, auto = self.averages
        # PHAT on averaged spectra: <X2 X1*> / <|X1||X2|>, linear in the sources' contributions;
        # the weighted cross-spectrum as interleaved (Re, Im) floats for the lag-basis product
        gv = self._gv  # rewritten every hop: nothing keeps it past the hop
        phat_average(spec, self._sel.start, avg, auto, lam, first, self.config.phat_epsilon, gv)
        if measure_power:
            x1, x2 = spec[0, self._sel], spec[1, self._sel]
            power = 0.5 * (np.abs(x1) ** 2 + np.abs(x2) ** 2)
            band_power = np.add.reduceat(power, self._edges) / self._counts
        else:
            band_power = np.zeros(self.n_bands)
        curve = self.curve(gv)
        taus, heights, bands = self._refine(self._pick(curve), curve, gv, with_bands)
        return GccResult(
            taus, heights, bands, band_power, self.lag_s(), FrameCheck.OK, self._clean
        )

    def advance(self, tau_rate: float | None) -> tuple[float, bool]:
        """One hop's averaging step: the forgetting factor for the expected |tau_dot| [s/s]
        (``forgetting_for``) and whether the averages start anew (``first``: at the first hop
        and after ``reset``, when ``compiled.phat_average`` sets them to this hop's); the
        estimate ages by the hop (not the first hop's, which starts it, ``lag_s``)."""
        lam = self.forgetting_for(tau_rate)
        if self._avg is None:
            self._avg = np.empty(self._omega.size, dtype=np.complex64)
            self._auto = np.empty(self._omega.size, dtype=np.float32)
            self._age = 0.0
            return lam, True
        self._age = lam * (self._age + self.config.hop)
        return lam, False

    @property
    def averages(self) -> tuple[npt.NDArray[np.complex64], npt.NDArray[np.float32]]:
        """The averaged <X2 X1*> (n,) complex64 and <|X1||X2|> (n,) float32 over the band's n
        bins, that ``phat_average`` updates (allocated by the first ``advance``)."""
        assert self._avg is not None and self._auto is not None, "averages before advance"
        return self._avg, self._auto

    def warm(self) -> GccResult | None:
        """The last hop's peaks again, from the weighted cross-spectrum that hop left, changing
        no state (None before the first hop). The result is worthless; the point is that this
        hop's code and data (the lag basis alone is ~0.36 MB) are in the caches again when the
        next hop comes (``PipelineRunner``'s warm-up)."""
        if self._avg is None:
            return None
        gv = self._gv
        curve = self.curve(gv)
        taus, heights, bands = self._refine(self._pick(curve), curve, gv, True)
        return GccResult(taus, heights, bands, np.zeros(self.n_bands), self.lag_s(),
                         FrameCheck.OK, self._clean)

    @property
    def weighted(self) -> npt.NDArray[np.float32]:
        """(2 n,) float32: the hop's weighted cross-spectrum over the band's n bins, interleaved
        (Re, Im) (``compiled.phat_average`` writes it; rewritten every hop)."""
        return self._gv

    def peak_tables(self) -> PeakTables | None:
        """CLEAN's and the Newton refinement's tables, for compiled callers that pick and refine
        as ``process_spectra`` does; None unless this front-end does so (PHAT with CLEAN)."""
        if not self._clean:
            return None
        cfg, sub = self.config, self._subgrid
        return PeakTables(self._grid_lobe, cfg.max_peaks, float(cfg.min_relative_height),
                          max(self._block_reach, 1), sub.kx, sub.kv, sub.step_s,
                          float(sub.min_height), self._half_basis, self._omega, self._edges,
                          self._band_scale, self.lags, float(self._reach))

    def joint_tables(self) -> JointTables:
        """``deflate``'s tables for compiled callers (its lobe model holds for PHAT only)."""
        return self._joint.tables()

    def deflate(self, taus: FloatArray, heights: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Joint refinement of the peaks known to be sources (``service.dsp.joint``): remove
        the bias that each one's lobe puts on the others. PHAT only; other weightings are
        returned unchanged. taus (k,) [s], heights (k,) -> refined taus (k,) [s], amplitudes.
        """
        if self.config.weighting is not Weighting.PHAT:
            return taus, heights
        return self._joint.refine(taus, heights)

    def _make_fft_curve(self, band_start: int, half: int) -> FftLagCurve | None:
        """The FFT lag curve when configured, or when AUTO finds it the faster (FFTW, and a
        basis over 1 MiB: beyond that it leaves the caches between hops), else None."""
        cfg = self.config
        method = cfg.lag_curve
        if method is LagCurveMethod.BASIS:
            return None
        if cfg.weighting is not Weighting.PHAT:
            refusal = f"it serves PHAT only, not weighting = '{cfg.weighting.value}'"
        elif self.fft_backend is not FftBackend.FFTW:
            refusal = "it needs FFTW (pip install 'aural-servo[fftw]', fft_backend 'auto'/'fftw')"
        else:
            refusal = fft_curve_refusal(cfg.frame_length, cfg.grid_step_samples, band_start,
                                        self._omega.size, half)
        if method is LagCurveMethod.FFT:
            if refusal is not None:
                raise ConfigError(f"tdoa.gcc.lag_curve = 'fft': {refusal}")
        elif refusal is not None or self._half_basis.nbytes <= 1 << 20:
            return None
        return FftLagCurve(cfg.frame_length, cfg.grid_step_samples, band_start,
                           self._omega.size, half)

    def curve(self, gv: npt.NDArray[np.float32]) -> FloatArray:
        """The correlation on the coarse lag grid (2 h - 1,), from the weighted spectrum."""
        if self._fft_curve is not None:
            return self._fft_curve(gv)
        if self.config.weighting is Weighting.PHAT:
            return lag_curve(self._half_basis, gv)
        return self._nonlin_curve(gv.view(np.complex64))

    def _nonlin_curve(self, g: npt.NDArray[np.complex64]) -> FloatArray:
        re = self._cos * g.real + self._msin * g.imag
        dist = np.sqrt(np.maximum(2.0 - 2.0 * re, 0.0))
        return (1.0 - np.tanh(self._alpha * dist)).mean(axis=1, dtype=np.float64)

    def _pick(self, curve: FloatArray) -> npt.NDArray[np.intp]:
        """Indices of local maxima, highest first, min separation and relative height applied."""
        cfg = self.config
        if self._clean:
            return pick_clean(curve, self._grid_lobe, cfg.max_peaks, cfg.min_relative_height,
                              max(self._block_reach, 1), self._subgrid)
        return pick_maxima(curve, cfg.max_peaks, cfg.min_relative_height, self._min_sep,
                           self._block_reach)

    def _refine(
        self,
        idx: npt.NDArray[np.intp],
        curve: FloatArray,
        gv: npt.NDArray[np.float32],
        with_bands: bool = True,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Sub-sample lags (k,) [s], heights (k,) and band coherence (k, n_bands) of the peaks,
        highest first (``compiled.refine_peaks``).

        PHAT: one Newton step from the grid point with the exact first and second derivatives
        of the continuous correlation (precomputed basis rows), the height corrected to second
        order. NONLIN: a parabola through the grid neighbours.
        """
        if idx.size == 0:
            return np.zeros(0), np.zeros(0), np.zeros((0, self.n_bands))
        return refine_peaks(idx, curve, self._half_basis, gv, self._omega, self._edges,
                            self._band_scale, self.lags, self._reach,
                            self.config.weighting is Weighting.PHAT, with_bands)


"""Streaming TDOA tracker: ring buffer -> GCC-PHAT -> per-source Kalman tracks, one output per hop.

Typical use (the daemon, the benchmark and the tests all drive it this way, in one thread)::

    tracker = TdoaTracker(TdoaConfig(), n_sources=3, spacing=0.2, sample_rate=16000)
    for i in range(3):                       # each source alone, in order
        tracker.begin_identification(i)
        for block in blocks_of_source(i):
            tracker.push(block)
        tracker.end_identification()
    for block in stream:                     # all together; tau_rate = J_tau u if known
        for tracks in tracker.push(block, tau_rate):
            use(tracks)                      # service.messages.TdoaTracks

``push`` never raises on bad audio (silence, DC, clipping, NaN/Inf): such hops give no
estimate, the tracks coast and report confidence 0. It raises ConfigError only on misuse
(wrong shape or sample rate, wrong tau_rate length).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from service.dsp.compiled import phat_average
from service.dsp.config import Weighting
from service.dsp.gcc_phat import VERDICTS, FrameCheck, GccPhat, GccResult
from service.dsp.ring_buffer import RingBuffer
from service.dsp.ring_check import OK, RingCheck
from service.errors import AuralServoError, ConfigError
from service.geometry import SPEED_OF_SOUND, MicPair
from service.messages import AudioBlock, SourceTdoa, TdoaTracks
from service.tracking.association import expected_profiles
from service.tracking.config import AssociationMode, TdoaConfig
from service.tracking.hop import (
    average_and_track,
    identification_hop,
    pick_and_track,
    rate_hint,
    track_hop,
    warm_up,
)
from service.tracking.identification import (
    SAME_SOURCE_SAMPLES,
    IdentificationAccumulator,
    Identity,
    SourceIdentity,
    check_slot,
)
from service.tracking.tracks import (
    LOST,
    N_COLUMNS,
    N_MESSAGE,
    STARTED,
    STATE,
    STATES,
    parameters,
    start,
)

FloatArray = npt.NDArray[np.float64]


class TdoaTracker:
    """Ring buffer + GCC-PHAT + tracks for ``n_sources`` sources, microphones ``spacing`` [m]
    apart, audio at ``sample_rate`` [Hz]. Outputs are in identification (or band) order."""

    def __init__(
        self,
        config: TdoaConfig,
        n_sources: int,
        spacing: float,
        sample_rate: int,
        speed_of_sound: float = SPEED_OF_SOUND,
    ) -> None:
        tcfg = config.tracker
        if n_sources < 1:
            raise ConfigError(f"n_sources must be >= 1, got {n_sources}")
        if int(sample_rate) <= 0:
            raise ConfigError(f"sample_rate must be positive, got {sample_rate}")
        if tcfg.mode is AssociationMode.BAND_CODED and len(tcfg.source_bands_hz) != n_sources:
            raise ConfigError(
                f"band-coded mode needs one band per source: {len(tcfg.source_bands_hz)} bands "
                f"for {n_sources} sources"
            )
        self.config = config
        self.n_sources = int(n_sources)
        self.sample_rate = int(sample_rate)
        self.mics = MicPair(float(spacing), float(speed_of_sound))
        gcfg = config.gcc
        if tcfg.mode is AssociationMode.BAND_CODED:
            self._gccs = [
                GccPhat(gcfg, sample_rate, self.mics.max_tau, b) for b in tcfg.source_bands_hz
            ]
        else:
            self._gccs = [GccPhat(gcfg, sample_rate, self.mics.max_tau)]
        self._reach = self.mics.max_tau + gcfg.margin_samples / sample_rate
        self._ring = RingBuffer(gcfg.frame_length + gcfg.hop)
        self._tracks = np.zeros((self.n_sources, N_COLUMNS))  # rows: ``tracks``' columns
        self._tracks[:, STATE] = LOST
        self._set_up_hops()
        self._learned: list[SourceIdentity | None] = [None] * self.n_sources
        self._profiles: FloatArray | None = None
        self._identifying: int | None = None
        self._accumulator: IdentificationAccumulator | None = None
        self._stream_start: int | None = None
        self._next_end = gcfg.frame_length
        self._last_hop_end: int | None = None
        self._blind_until = 0  # ring count before which windows still hold a lone source
        self._bad_until = -1  # ring count up to which windows hold a bad segment
        self._bad_check = FrameCheck.OK

    def _set_up_hops(self) -> None:
        """The compiled hop's settings and buffers, its functions compiled (or loaded) now, not
        at a real-time hop."""
        tcfg, gcc = self.config.tracker, self._gccs[0]
        min_separation_s = self.config.gcc.min_peak_separation_samples / self.sample_rate
        self._par = parameters(tcfg, self._reach, min_separation_s)
        self._out = np.zeros((self.n_sources, N_MESSAGE))  # the hop's messages (``hop``)
        self._warm_out = np.zeros((self.n_sources, N_MESSAGE))
        self._unknown = np.full(self.n_sources, np.nan)  # the rates of a push without any
        self._check = RingCheck(self._ring, self.config.gcc, gcc.window)
        self._banded = tcfg.mode is AssociationMode.BAND_CODED
        # the joint refinement needs PHAT (its lobe model) and sources sharing one GCC
        phat = self.config.gcc.weighting is Weighting.PHAT
        self._joint = tcfg.joint_refinement and phat and not self._banded
        self._joint_tables = tuple(gcc.joint_tables())
        peaks = gcc.peak_tables()
        # a PHAT front-end with CLEAN: each tracking hop in one or two compiled calls
        self._fused_tables = None if peaks is None or self._banded else \
            (*peaks, *self._joint_tables)
        warm_up(None if self._fused_tables is None else gcc.curve_by_fft)

    # ----------------------------------------------------------------- identification
    def begin_identification(self, source_index: int) -> None:
        """Source ``source_index`` now plays alone: learn its tau and signature from the hops
        pushed until ``end_identification``; the other tracks are frozen meanwhile."""
        if self.config.tracker.mode is AssociationMode.BAND_CODED:
            raise ConfigError("band-coded sources need no identification")
        if not 0 <= source_index < self.n_sources:
            raise ConfigError(f"source index {source_index} not in [0, {self.n_sources})")
        self._identifying = int(source_index)
        settle = self.config.tracker.identification_settle_hops
        self._accumulator = IdentificationAccumulator(settle)
        self._gccs[0].reset()
        self._blind_until = self._ring.total_written + self.config.gcc.frame_length
        self._tracks[source_index, STARTED], self._tracks[source_index, STATE] = 0.0, LOST

    def end_identification(self, onset_tau_s: float | None = None) -> SourceIdentity:
        """Finish the current source's identification; its track restarts at the learned tau.
        ``onset_tau_s`` [s], the TDOA of the source's onset (``tracking.onset``), picks the
        peak of its direct path among those of the hops (``tracker.onset_match_s``).

        Raises IdentificationError if no usable hop was seen, ScheduleError or SpacingError
        when the slot contradicts the configuration (``identification.check_slot``).
        """
        if self._identifying is None or self._accumulator is None:
            raise ConfigError("end_identification() without begin_identification()")
        index, acc = self._identifying, self._accumulator
        self._identifying, self._accumulator = None, None
        self._gccs[0].reset()
        self._blind_until = self._ring.total_written + self.config.gcc.frame_length
        learned = acc.finish(index, onset_tau_s, self.config.tracker.onset_match_s)
        self._learned[index] = learned
        same = SAME_SOURCE_SAMPLES / self.sample_rate
        try:
            check_slot(self._learned, index, self._reach, self.mics.max_tau, same)
        except AuralServoError:
            self._learned[index] = None  # not an identity to track with
            raise
        self._start_from(index, learned)
        if all(s is not None for s in self._learned):
            self._set_profiles(self.identity_or_raise())
        return learned

    def identify(self, blocks_per_source: Sequence[Iterable[AudioBlock]]) -> Identity:
        """Run the whole identification: source i alone for the blocks ``blocks_per_source[i]``."""
        if len(blocks_per_source) != self.n_sources:
            raise ConfigError(f"need blocks for {self.n_sources} sources")
        for i, blocks in enumerate(blocks_per_source):
            self.begin_identification(i)
            for block in blocks:
                self.push(block)
            self.end_identification()
        return self.identity_or_raise()

    @property
    def front_end(self) -> GccPhat:
        """The (first) GCC-PHAT front-end: its FFT backend and lag-curve method (``doctor``)."""
        return self._gccs[0]

    @property
    def identity(self) -> Identity | None:
        """The learned identity once every source is identified (or loaded), else None."""
        if any(s is None for s in self._learned):
            return None
        centres = tuple(float(f) for f in self._gccs[0].band_centres_hz())
        sources = tuple(s for s in self._learned if s is not None)
        return Identity(sources, centres, self.sample_rate, self.mics.spacing)

    def identity_or_raise(self) -> Identity:
        identity = self.identity
        if identity is None:
            raise ConfigError("not every source has been identified")
        return identity

    def load_identity(self, identity: Identity | dict[str, Any]) -> None:
        """Use a stored identity (``Identity`` or its ``to_dict()``); tracks restart from it."""
        ident = identity if isinstance(identity, Identity) else Identity.from_dict(identity)
        if len(ident.sources) != self.n_sources or ident.sample_rate != self.sample_rate:
            raise ConfigError("stored identity does not match n_sources / sample_rate")
        if abs(ident.spacing - self.mics.spacing) > 1e-6:
            raise ConfigError(
                f"stored identity is for a {ident.spacing} m pair, not {self.mics.spacing} m"
            )
        if len(ident.band_centres_hz) != self._gccs[0].n_bands:
            raise ConfigError("stored identity has another number of signature bands")
        self._learned = list(ident.sources)
        for i, s in enumerate(ident.sources):
            self._start_from(i, s)
        self._set_profiles(ident)

    def _set_profiles(self, identity: Identity) -> None:
        """Expected band profiles; kept only if they tell the sources apart at all."""
        profiles = expected_profiles(identity.band_power())
        spread = float(np.ptp(profiles, axis=0).max()) if profiles.size else 0.0
        # ~1 s of white noise gives band shares within ~0.05 of one another: not a signature
        useful = self.config.tracker.signature_weight > 0 and spread > 0.2
        self._profiles = profiles if useful else None

    def _start_from(self, index: int, learned: SourceIdentity) -> None:
        tau_std = max(self.config.tracker.init_std_s, learned.tau_std_s)
        start(self._tracks[index], learned.tau_s, tau_std, self._par)

    # ----------------------------------------------------------------- streaming
    def push(self, block: AudioBlock, tau_rate: npt.ArrayLike | None = None) -> list[TdoaTracks]:
        """Feed one block; one TdoaTracks per hop completed inside it.

        tau_rate : (n_sources,) predicted d tau/dt [s/s] = J_tau u from the commanded velocity,
            or None when the motion is unknown (non-finite entries count as unknown). An entry
            of exactly 0 says the array is commanded still: the sources being static, that
            track coasts without its unexplained rate while it has no measurement
            (``tracks.predict``).
        """
        samples = np.asarray(block.samples)
        if samples.ndim != 2 or samples.shape[1] != 2:
            raise ConfigError(f"audio block must be (n, 2), got {samples.shape}")
        if int(block.sample_rate) != self.sample_rate:
            raise ConfigError(f"block at {block.sample_rate} Hz, tracker at {self.sample_rate} Hz")
        rate = self._rates(tau_rate)
        if self._stream_start is None:
            self._stream_start = int(block.first_sample)
        expected = self._stream_start + self._ring.total_written
        out: list[TdoaTracks] = []
        skip = expected - int(block.first_sample)
        if skip < 0:  # a gap in the stream: silence; no window that overlaps it gives an estimate
            end = self._ring.total_written - skip
            self._bad_until = max(self._bad_until, end + self.config.gcc.frame_length - 1)
            self._bad_check = FrameCheck.SILENT
            self._feed(None, -skip, rate, out)
            skip = 0
        if skip < samples.shape[0]:
            self._feed(samples[skip:] if skip else samples, samples.shape[0] - skip, rate, out)
        return out

    def _rates(self, tau_rate: npt.ArrayLike | None) -> FloatArray:
        """The push's rates (n_sources,) [s/s], NaN where not known, as the hop takes them."""
        if tau_rate is None:
            return self._unknown
        rate = np.asarray(tau_rate, dtype=float)
        if rate.ndim != 1 or not rate.flags.c_contiguous:  # one layout: one compiled hop
            rate = np.ascontiguousarray(rate.reshape(-1))
        if rate.size != self.n_sources:
            raise ConfigError(f"tau_rate must have {self.n_sources} entries, got {rate.size}")
        return rate

    def _feed(self, samples: np.ndarray | None, n: int, rate: FloatArray,
              out: list[TdoaTracks]) -> None:
        start = self._stream_start or 0
        hop = self.config.gcc.hop
        for end in self._ring.write_by_hops(samples, n, self._next_end, hop):
            fused = self._check_segment()
            out.append(self._hop(start + end, rate, fused))
            self._next_end = end + hop

    def _check_segment(self) -> bool:
        """Judge the hop's newest samples in the ring (at the first hop the whole window, whose
        older samples no earlier hop judged); a bad segment blinds every window that holds it.
        Returns whether the fused hop (``_fused_hop``) analyses this window: it is then
        windowed into the FFT's input already (``ring_check.check_and_window``).

        Checking fixed hop-long segments (not the caller's blocks) keeps the result independent
        of how the stream was cut into blocks.
        """
        total = self._ring.total_written
        fused = self._fused_tables is not None and self._identifying is None and \
            total > self._bad_until and total >= self._blind_until
        code = self._check(total, fused, self._gccs[0].fft_input)  # a copy's own buffer
        if code == OK:
            return fused
        gcfg = self.config.gcc
        self._bad_check = VERDICTS[code]
        self._bad_until = max(self._bad_until, total - gcfg.hop + gcfg.frame_length)
        return False

    def _hop(self, end_index: int, rate: FloatArray, fused: bool = False) -> TdoaTracks:
        """Analyse the window ending just before stream index ``end_index`` (``fused``: by
        the fused hop, on the frame ``_check_segment`` windowed)."""
        last = self._last_hop_end
        dt = 0.0 if last is None else (end_index - last) / self.sample_rate
        self._last_hop_end = end_index
        written = self._ring.total_written
        if fused:
            self._fused_hop(dt, rate)
        else:
            if written <= self._bad_until:
                results = [g.empty(self._bad_check) for g in self._gccs]
            elif written < self._blind_until:  # no peaks: the tracks coast
                results = [g.empty(FrameCheck.OK) for g in self._gccs]
            else:
                results = self._analyse(rate)
            if self._accumulator is not None:
                self._accumulator.add(results[0])
            self._track(results, dt, rate, self._out)
        index = end_index - 1
        return TdoaTracks(index, index / self.sample_rate, self._messages())

    def _fused_hop(self, dt: float, rate: FloatArray) -> None:
        """A tracking hop on the frame that ``check_and_window`` windowed into the FFT's input:
        the FFT, the averaging step, then one compiled call (the basis product for the lag
        curve) or two around the FFT curve (``hop.average_and_track``, ``pick_and_track``)."""
        gcc, tables = self._gccs[0], self._fused_tables
        assert tables is not None
        spec = gcc.transform()
        lam, first = gcc.advance(rate_hint(self._tracks, rate))
        (avg, auto), gv, lag_s = gcc.averages, gcc.weighted, gcc.lag_s()
        eps, bands, profiles = self.config.gcc.phat_epsilon, self._profiles is not None, \
            self._signatures()
        if gcc.curve_by_fft:
            phat_average(spec, gcc.band_start, avg, auto, lam, first, eps, gv)
            pick_and_track(gcc.curve(gv), gv, bands, self._tracks, dt, rate, lag_s, profiles,
                           self._par, self._out, self._joint, *tables)
        else:
            average_and_track(spec, gcc.band_start, avg, auto, lam, first, eps, gv, bands,
                              self._tracks, dt, rate, lag_s, profiles, self._par, self._out,
                              self._joint, *tables)

    def _track(self, results: list[GccResult], dt: float, rate: FloatArray, out: FloatArray,
               tracks: FloatArray | None = None) -> None:
        """The hop of ``tracks`` (the tracker's by default) on the front-ends' results, its
        messages' values into ``out``."""
        tracks = self._tracks if tracks is None else tracks
        valid = all(r.valid for r in results)
        first = results[0]
        if self._identifying is not None:
            identification_hop(tracks, self._identifying, dt, valid, first.taus, first.heights,
                               first.lag_s, self._par, out)
            return
        if self._banded:  # every band's peaks, each tagged with its band's track
            taus = np.concatenate([r.taus for r in results])
            heights = np.concatenate([r.heights for r in results])
            bands = np.concatenate([r.band_coherence for r in results])
            owner = np.repeat(np.arange(len(results)), [r.taus.size for r in results])
        else:
            taus, heights, bands, owner = first.taus, first.heights, first.band_coherence, \
                _NO_OWNER
        track_hop(tracks, dt, rate, valid, taus, heights, bands, owner, self._banded,
                  first.lag_s, first.cleaned, self._signatures(), self._par, out, self._joint,
                  *self._joint_tables)

    def _messages(self) -> tuple[SourceTdoa, ...]:
        """The messages of the hop just run (``_out``)."""
        return tuple(SourceTdoa(tau, std, conf, STATES[int(state)], nis, mismatch)
                     for tau, std, conf, state, nis, mismatch in self._out.tolist())

    def _signatures(self) -> FloatArray:
        """The profiles the association compares signatures with (none: an empty array)."""
        return self._profiles if self._profiles is not None else _NO_PROFILES

    def hop_within(self, frames: int) -> bool:
        """Whether a block of ``frames`` samples, pushed next, completes a hop."""
        return self._next_end - self._ring.total_written <= frames

    def warm(self) -> None:
        """The last hop's analysis and association again on the data it left, changing no
        state: the next hop finds its code and data in the caches (``PipelineRunner``)."""
        gcfg = self.config.gcc
        if self._ring.total_written < gcfg.frame_length:
            return
        self._spectra()  # the hop's scratch buffers
        results = [g.warm() for g in self._gccs]
        if self._identifying is None and all(r is not None for r in results):
            self._track(results, 0.0, self._unknown, self._warm_out,  # type: ignore[arg-type]
                        self._tracks.copy())

    def _analyse(self, rate: FloatArray) -> list[GccResult]:
        spec = self._spectra()  # every segment of the window already passed the checks
        identifying = self._identifying is not None
        hint = None if identifying else rate_hint(self._tracks, rate)
        bands = self._profiles is not None
        return [g.process_spectra(spec, hint, identifying, bands) for g in self._gccs]

    def _spectra(self) -> np.ndarray:
        """(2, n_bins) complex64 spectra of the ring's latest window: the first front-end's
        buffer, shared by every band's front-end for this hop."""
        return self._gccs[0].spectra_of_ring(self._ring)


_NO_OWNER = np.zeros(0, dtype=np.intp)
_NO_PROFILES = np.zeros((0, 1))

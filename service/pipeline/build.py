"""The one place the service's chain is wired: source -> front-end -> tracker -> servo stage.

``build_pipeline`` builds the stages for a ServiceConfig and a taught home (daemon, replay, the
closed-loop simulation, experiments and benches all build theirs here), ``open_pipeline`` opens
the configured source beside it, and ``build_tracker`` (``build_tdoa_tracker`` without a
service configuration) and ``build_front_end`` build the first stages alone (teaching, the
``tdoa`` command, the TDOA bench).

Teaching: with the robot at the home, the sources play in succession (identification) and
then together; tau* of each source is the median of its tracked TDOA over ``seconds`` and its
spread 1.4826 x the median absolute deviation (``taught_tau_star``: a median farther than
``tracker.teach_max_jump_samples`` from the tau identified alone means the track jumped to a
reflection, and the identified tau is used). Band-coded sources (``tdoa.tracker.mode =
"band_coded"``) have their identity by construction: no phase, all sources play from the start,
and tau* is the median over the hops where each source was tracked.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from service.beacons.frontend import BeaconFrontEnd
from service.compiling import compile_notice
from service.config import ServiceConfig
from service.control.distance import DistanceEstimator
from service.control.law import DofSelection, ServoLaw, pseudo_inverse
from service.dsp.config import GccPhatConfig
from service.dsp.gcc_phat import GccPhat
from service.errors import ConfigError
from service.geometry import MicPair
from service.home import HomeFile
from service.kinematics import DriveModel
from service.messages import AudioBlock, FloatArray, TrackState
from service.pipeline.pipeline import ServicePipeline
from service.pipeline.servo import ServoStage
from service.pipeline.supervisor import Supervisor
from service.sources import FrameSource, make_source
from service.tracking import Identity, TdoaConfig, TdoaTracker
from service.tracking.config import AssociationMode
from service.tracking.identification import taught_tau_star_of
from service.tracking.phases import HopSegments, IdentificationPhases

log = logging.getLogger("aural_servo.build")

# A source counts as tracked during teaching when it is TRACKING with enough confidence in at
# least this fraction of the hops.
TRACKED_FRACTION = 0.8


def build_front_end(gcc: GccPhatConfig, sample_rate: int, mics: MicPair) -> GccPhat:
    """The GCC-PHAT front-end alone, frame by frame (the tracker builds its own inside)."""
    with compile_notice():
        return GccPhat(gcc, sample_rate, mics.max_tau)


def build_tdoa_tracker(tdoa: TdoaConfig, n_sources: int, mics: MicPair, sample_rate: int
                       ) -> TdoaTracker:
    """Front-end and tracker of ``n_sources`` sources heard by ``mics`` at ``sample_rate`` [Hz]
    (for the tools that have no service configuration)."""
    with compile_notice():
        return TdoaTracker(tdoa, n_sources, mics.spacing, sample_rate, mics.speed_of_sound)


def build_tracker(config: ServiceConfig) -> TdoaTracker | BeaconFrontEnd:
    """The per-hop TDOA stage of the service's configuration: matched filters in beacon mode,
    else the GCC-PHAT front-end and tracker (a first run compiles its control law meanwhile, in
    a second process: ``compiling.compile_notice``)."""
    mics = config.microphones.mic_pair()
    with compile_notice(law_follows=True):
        if config.beacons.enabled:
            return BeaconFrontEnd.from_service_config(config)
        return TdoaTracker(config.tdoa, config.source_count(), mics.spacing,
                           config.source.sample_rate, mics.speed_of_sound)


def band_coded(config: ServiceConfig) -> bool:
    """Whether each source owns a band or a beacon code (identity by construction, no
    identification phase)."""
    return config.tdoa.tracker.mode is AssociationMode.BAND_CODED or config.beacons.enabled


def required_dof(config: ServiceConfig) -> int:
    """DOF the base has: 3 for a holonomic base, 2 for a unicycle."""
    return 3 if config.microphones.base_model is DriveModel.HOLONOMIC else 2


def build_pipeline(
    config: ServiceConfig,
    home: HomeFile,
    distance: Callable[[], FloatArray] | None = None,
    estimator: DistanceEstimator | None = None,
    hold_on_contradiction: bool = False,
) -> ServicePipeline:
    """Tracker + servo stage for a taught home, checked against the configuration.

    The law's distances ell (n,) [m] come from ``distance`` when given, from ``estimator``
    (learnt online from the motion; the law then falls back to ell* on a hop where they make
    the task ill-conditioned) when given, else they are ell* of the home (its
    ``desired_distance_m``, else ``control.desired_distance_m``)."""
    if distance is not None and estimator is not None:
        raise ValueError("the law's distances come from a provider or an estimator, not both")
    mics = config.microphones
    home.check_matches(mics.spacing_m, config.source.sample_rate, config.source_count(),
                       speed_of_sound=mics.speed_of_sound)
    tracker = build_tracker(config)
    identify_seconds: float | None = config.identification.seconds_per_source
    if band_coded(config):
        identify_seconds = None  # each band is one source: nothing to learn
    elif config.identification.from_home:
        if not home.identity:
            raise ConfigError("identification.from_home is set but the home file has none")
        tracker.load_identity(home.identity)
        identify_seconds = None
    if identify_seconds is None and config.identification.gap_s > 0:
        log.warning("identification.gap_s = %g s is unused: no identification phase runs "
                    "(band-coded sources, or identities from the home file)",
                    config.identification.gap_s)
    dof = DofSelection.for_base(mics.base_model, mics.mounting())
    desired = home.desired_distance_m or config.control.desired_distance_m
    if estimator is not None:

        def distance() -> FloatArray:  # the estimate as it stands at each hop
            return estimator.distances

    with compile_notice():
        law = ServoLaw.for_home(config.control, home.tau_star(), mics.mic_pair().max_tau,
                                desired, dof)
        servo = ServoStage(law, Supervisor(config.supervisor), mics.mounting(), mics.base_model,
                           distance, fall_back_to_desired=estimator is not None)
    taught = Identity.from_dict(home.identity) if home.identity else None
    return ServicePipeline(tracker, servo, identify_seconds, estimator,
                           identify_gap_s=config.identification.gap_s, taught=taught,
                           hold_on_contradiction=hold_on_contradiction)


@contextlib.contextmanager
def open_pipeline(
    config: ServiceConfig,
    home: HomeFile,
    distance: Callable[[], FloatArray] | None = None,
    estimator: DistanceEstimator | None = None,
    hold_on_contradiction: bool = False,
) -> Iterator[tuple[FrameSource, ServicePipeline]]:
    """(the configured source, open in the block and closed after it; ``build_pipeline``'s
    pipeline that its blocks go through). The pipeline is built first: its compiled code is
    loaded before a live source starts capturing."""
    pipeline = build_pipeline(config, home, distance, estimator, hold_on_contradiction)
    with make_source(config.source) as source:
        yield source, pipeline


def home_condition_number(config: ServiceConfig, tau_star: FloatArray) -> float:
    """Condition number of J_tau / A at the home with the configured ell* (what the law sees)."""
    law = ServoLaw.for_home(
        config.control,
        tau_star,
        config.microphones.mic_pair().max_tau,
        config.control.desired_distance_m,
        DofSelection.for_base(config.microphones.base_model, config.microphones.mounting()),
    )
    task = law.interaction.desired_matrix / law.max_tau @ law.dof.matrix
    return pseudo_inverse(task).condition_number


def teach(config: ServiceConfig, source: FrameSource, seconds: float) -> HomeFile:
    """Identify the sources, then record tau* for ``seconds`` of all sources together.

    Raises ConfigError when there are, or when fewer are tracked, fewer sources than the
    base's DOF need; logs a warning
    with the condition number when the home is near a singular configuration.
    """
    check_enough_sources(config)
    tracker = build_tracker(config)
    per_source = None if band_coded(config) else config.identification.seconds_per_source
    end_s = seconds if per_source is None else tracker.n_sources * per_source + seconds
    taus, good = _record(tracker, source, per_source, end_s, config)
    _check_tracked(config, good)
    tau_star, spread, identity = _tau_star(config, tracker, taus, good)
    condition = home_condition_number(config, tau_star)
    if condition > config.supervisor.max_condition_number / 4:
        log.warning(
            "home is near a singular configuration (condition number %.0f): the sources and "
            "the home may be close to one circle (Section III-C); move the home or add a source",
            condition,
        )
    mics = config.microphones
    return HomeFile(
        created_utc=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        spacing_m=mics.spacing_m,
        speed_of_sound=mics.speed_of_sound,
        sample_rate=config.source.sample_rate,
        tau_star_s=tuple(float(v) for v in tau_star),
        tau_spread_s=tuple(float(v) for v in spread),
        condition_number=condition,
        identity=identity,
    )


def check_enough_sources(config: ServiceConfig) -> None:
    """Refuse, before teaching, a layout with fewer sources than the base's DOF: one source
    controls one DOF, however well each is tracked."""
    n, needed = config.source_count(), required_dof(config)
    if n < needed:
        fewer = ', or microphones.base_model = "unicycle" (2 DOF)' if n == 2 else ""
        raise ConfigError(
            f"{n} source{'s' if n > 1 else ''} cannot home the base's {needed} DOF, one "
            f"source controlling one DOF: add sources{fewer}"
        )


def _check_tracked(config: ServiceConfig, good: np.ndarray) -> None:
    """Refuse a home where fewer sources were tracked (``good`` (T, n)) than the DOF need; with
    band-coded sources, where any is not (no tau identified alone to fall back on, as the
    identified mode has)."""
    if len(good) < 5:
        raise ConfigError(
            f"teaching saw only {len(good)} hops with all sources playing: give more seconds"
        )
    share = good.mean(axis=0)
    tracked = share >= TRACKED_FRACTION
    needed = required_dof(config)
    if int(tracked.sum()) < needed:
        raise ConfigError(
            f"only {int(tracked.sum())} of {good.shape[1]} sources were tracked reliably at "
            f"home (sources {np.flatnonzero(~tracked).tolist()} were not); the base's "
            f"{needed} DOF need {needed}"
        )
    if band_coded(config) and not tracked.all():
        weak = np.flatnonzero(~tracked)
        raise ConfigError(
            f"band-coded sources {weak.tolist()} were not tracked reliably at home "
            f"({', '.join(f'{100 * share[i]:.0f} %' for i in weak)} of the hops): check "
            f"their bands (tdoa.tracker.source_bands_hz) and that they play"
        )


def _tau_star(
    config: ServiceConfig, tracker: TdoaTracker, taus: FloatArray, good: np.ndarray
) -> tuple[FloatArray, FloatArray, dict[str, Any]]:
    """tau* (n,) [s], spread (n,) [s] and the identity to keep in the home file."""
    if band_coded(config):  # every source tracked (_check_tracked)
        tau_star, spread = tracked_median(taus, good)
        return tau_star, spread, {}
    known = tracker.identity_or_raise()
    max_jump = config.tdoa.tracker.teach_max_jump_samples
    tau_star, spread, jumped = taught_tau_star_of(taus, known, max_jump)
    if jumped.any():
        log.warning(
            "sources %s: the tracked tau moved more than %g sample from the tau identified "
            "alone (a reflection took over); tau* is the identified tau for them",
            np.flatnonzero(jumped).tolist(), max_jump,
        )
    return tau_star, spread, known.to_dict()


def _pieces_until(source: FrameSource, segments: HopSegments, end_s: float,
                  identify_s: float) -> Iterator[AudioBlock]:
    """The source's blocks cut into hop-segment pieces (``HopSegments.cut``), up to the first
    segment that starts ``end_s`` [s of stream] or more after the first sample: the same hops
    whatever the source's block size. ConfigError when the source ends before: during the
    ``identify_s`` [s] of identification, or before the end of teaching."""
    heard = 0
    while (block := source.read()) is not None:
        for piece in segments.cut(block):
            first = segments.first
            assert first is not None
            if (segments.segment_start(piece.first_sample) - first) / piece.sample_rate >= end_s:
                return
            heard = piece.first_sample + piece.n_frames - first
            yield piece
    heard_s = heard / source.sample_rate
    if heard_s >= end_s:  # it ended right after the last segment that teaching needs
        return
    if heard_s < identify_s:
        raise ConfigError(f"the source ended after {heard_s:.1f} s, during identification "
                          f"({identify_s:g} s): record longer")
    raise ConfigError(f"the source ended after {heard_s:.1f} s, before the end of teaching "
                      f"at {end_s:g} s (identification included): record longer or teach for "
                      "fewer seconds")


def tracked_median(taus: FloatArray, good: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """tau* (n,) [s] and spread (n,) [s] (1.4826 x the MAD) of each column of taus (T, n) over
    the hops where that source was tracked (``good`` (T, n), at least one per column)."""
    columns = [taus[good[:, i], i] for i in range(taus.shape[1])]
    tau_star = np.array([np.median(c) for c in columns])
    spread = np.array(
        [1.4826 * np.median(np.abs(c - t)) for c, t in zip(columns, tau_star, strict=True)]
    )
    return tau_star, spread


def _record(
    tracker: TdoaTracker,
    source: FrameSource,
    per_source: float | None,
    end_s: float,
    config: ServiceConfig,
) -> tuple[FloatArray, np.ndarray]:
    """Run identification on the schedule (none when ``per_source`` is None), then collect
    (taus, usable flags) until ``end_s`` [s of stream]."""
    phases = (None if per_source is None
              else IdentificationPhases(tracker, per_source, config.identification.gap_s))
    segments = HopSegments.of(tracker) if phases is None else phases.segments
    taus, good = [], []
    min_conf = config.supervisor.min_confidence
    identify_s = 0.0 if per_source is None else tracker.n_sources * per_source
    for piece in _pieces_until(source, segments, end_s, identify_s):
        identifying = None if phases is None else phases.advance(piece)
        for tracks in tracker.push(piece):
            if identifying is None:
                taus.append(tracks.taus())
                good.append([s.state is TrackState.TRACKING and s.confidence >= min_conf
                             for s in tracks.sources])
    return np.array(taus), np.array(good, dtype=bool).reshape(-1, tracker.n_sources)

"""The lockstep acoustic closed loop: simulated room -> tracker -> control law -> kinematic base.

No bus and no threads: one block of audio per hop, rendered at the base's current mic pose;
the hop's twist is applied to the simulated base for the block's duration. Deterministic for a
seed, faster than real time.

The home is taught in the room (the paper's protocol): the sources play in succession, then
together, with the robot at home; tau* is the median of the tracked TDOAs over ``teach_s``
(``tracking.identification.taught_tau_star``: a track that jumped to a reflection takes the tau
identified alone).
"""

from __future__ import annotations

import datetime as dt
import enum
import math
from dataclasses import dataclass, field

import numpy as np

from adapters.config import SimBaseConfig
from adapters.sim_base import SimBase
from service.config import IdentificationConfig, MicrophonesConfig, ServiceConfig
from service.control.config import ControlConfig
from service.control.distance import DistanceEstimator, DistanceEstimatorConfig
from service.errors import GeometryError
from service.geometry import FieldModel, directions_and_distances, ideal_tau
from service.home import HomeFile
from service.kinematics import Mounting
from service.messages import FloatArray, Pose2D
from service.pipeline.build import build_tracker, home_condition_number, open_pipeline
from service.pipeline.supervisor import ServoState, SupervisorConfig
from service.scene import PoseConfig
from service.simulation.ideal import pose_errors
from service.sources import make_source
from service.sources.config import SimSourceConfig
from service.sources.sim_room import SimRoomSource
from service.tracking import TdoaConfig
from service.tracking.identification import taught_tau_star_of
from service.tracking.phases import IdentificationPhases


class DistanceMode(enum.Enum):
    """Where the law's distances ell come from (for the strategies that use them)."""

    TRUE = "true"  # geometry of the simulation
    DESIRED = "desired"  # ell* at home, constant
    ESTIMATED = "estimated"  # online estimate from motion (service.control.distance)


@dataclass(frozen=True)
class LoopSettings:
    """One closed-loop run: time limit after identification [s], success tolerances on the
    mic-frame pose [m], [deg], and where the law's distances come from."""

    max_time_s: float = 40.0
    success_position_m: float = 0.05
    success_heading_deg: float = 2.0
    teach_s: float = 2.0
    distance_mode: DistanceMode = DistanceMode.TRUE
    base: SimBaseConfig = field(default_factory=SimBaseConfig)
    mounting: Mounting = field(default_factory=Mounting)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)


@dataclass(frozen=True)
class TaughtHome:
    """The home taught in the room at mic-frame pose ``pose``: the service's home file, whose
    ell* (``desired_distance_m``) is the true distance of each source there."""

    pose: Pose2D
    home: HomeFile

    @property
    def tau_star(self) -> FloatArray:
        """tau* (n,) [s]."""
        return self.home.tau_star()

    @property
    def tau_spread(self) -> FloatArray:
        """Spread of tau over teaching (n,) [s]."""
        return np.array(self.home.tau_spread_s)

    @property
    def distance(self) -> FloatArray:
        """True ell* (n,) [m]."""
        return np.array(self.home.desired_distance_m)


@dataclass(frozen=True)
class LoopRun:
    """Per hop: times (T,) [s] since the end of identification, true mic poses (T, 3),
    measured tau (T, n) [s], their confidences (T, n), true near-field tau (T, n) [s], twists
    (T, 3), states (T,) and the supervisor's reasons (T,); ``final_detail`` the last hop's
    status detail (which sources failed the integrity monitor, what to fix ...)."""

    times: FloatArray
    poses: FloatArray
    taus: FloatArray
    true_taus: FloatArray
    twists: FloatArray
    states: tuple[str, ...]
    success: bool
    final_position_error_m: float
    final_heading_error_deg: float
    converged_at_s: float | None
    failure: str = ""
    distance_estimates: FloatArray | None = None
    reasons: tuple[str, ...] = ()
    confidences: FloatArray | None = None
    final_detail: str = ""


def loop_config(
    room: SimSourceConfig,
    tdoa: TdoaConfig,
    control: ControlConfig,
    settings: LoopSettings,
    start: Pose2D,
) -> ServiceConfig:
    """The service's settings for one run: the room as source, one hop per block, the mic
    frame at ``start``; the loop's supervisor, base and mounting."""
    mounting = settings.mounting
    start_cfg = PoseConfig(x=start.x, y=start.y, theta_deg=math.degrees(start.theta))
    return ServiceConfig(
        source=room.model_copy(update={"start_pose": start_cfg, "block_size": tdoa.gcc.hop}),
        identification=IdentificationConfig(
            seconds_per_source=room.identification_s, gap_s=room.identification_gap_s
        ),
        tdoa=tdoa,
        microphones=MicrophonesConfig(
            spacing_m=room.mic_spacing,
            offset_x_m=mounting.offset_x,
            offset_y_m=mounting.offset_y,
            yaw_deg=math.degrees(mounting.yaw),
            base_model=settings.base.model,
        ),
        control=control,
        supervisor=settings.supervisor,
    )


def teach_home(room: SimSourceConfig, tdoa: TdoaConfig, home: Pose2D, teach_s: float) -> TaughtHome:
    """Identify the sources and measure tau* with the microphones held at ``home``."""
    config = loop_config(room, tdoa, ControlConfig(), LoopSettings(), home)
    tracker = build_tracker(config)
    end = room.identification_s * len(room.sources) + teach_s
    phases = IdentificationPhases(tracker, room.identification_s, room.identification_gap_s)
    samples: list[FloatArray] = []
    with make_source(config.source) as source:
        while (block := source.read()) is not None and block.start_time < end:
            identifying = phases.advance(block)
            for tracks in tracker.push(block):
                if identifying is None:
                    samples.append(tracks.taus())
    identity = tracker.identity_or_raise()
    median, spread, _ = taught_tau_star_of(samples, identity, tdoa.tracker.teach_max_jump_samples)
    _, ell = directions_and_distances(home, np.array([s.position for s in room.sources]))
    mics = config.microphones
    taught = HomeFile(
        created_utc=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        spacing_m=mics.spacing_m,
        speed_of_sound=mics.speed_of_sound,
        sample_rate=config.source.sample_rate,
        tau_star_s=tuple(float(v) for v in median),
        tau_spread_s=tuple(float(v) for v in spread),
        desired_distance_m=tuple(float(v) for v in ell),
        condition_number=home_condition_number(config, median),
        identity=identity.to_dict(),
    )
    return TaughtHome(home, taught)


def run_closed_loop(
    room: SimSourceConfig,
    tdoa: TdoaConfig,
    control: ControlConfig,
    taught: TaughtHome,
    start: Pose2D,
    settings: LoopSettings | None = None,
) -> LoopRun:
    """Home from mic-frame pose ``start`` to ``taught.pose`` through the acoustic loop."""
    cfg = settings or LoopSettings()
    config = loop_config(room, tdoa, control, cfg, start)
    mics = config.microphones.mic_pair()
    positions = np.array([s.position for s in room.sources])
    base = SimBase.at_mic_pose(start, cfg.base, mounting=cfg.mounting)
    estimator, distance = None, None
    if cfg.distance_mode is DistanceMode.ESTIMATED:
        prior = DistanceEstimatorConfig(prior_m=float(np.mean(taught.distance)))
        estimator = DistanceEstimator(len(positions), prior)
    elif cfg.distance_mode is DistanceMode.TRUE:
        def distance() -> FloatArray:
            return directions_and_distances(base.mic_pose, positions)[1]

    with open_pipeline(config, taught.home, distance, estimator) as (source, pipeline):
        assert isinstance(source, SimRoomSource)  # loop_config's source is the room
        return _loop(source, pipeline, base, taught, positions, mics, cfg, estimator)


def _loop(source, pipeline, base, taught, positions, mics, cfg, estimator) -> LoopRun:
    id_end = source.schedule.identification_end_s
    rows: dict[str, list] = {k: [] for k in ("t", "pose", "tau", "conf", "true", "twist", "state",
                                                "reason", "ell")}
    converged_at, failure, detail = None, "", ""
    while True:
        block = source.read()
        if block is None:
            break
        dt = block.n_frames / block.sample_rate
        for hop in pipeline.push(block):
            base.apply(hop.twist, base.time)
            t = hop.tracks.time_s - id_end
            if t < 0:
                continue
            mic = base.mic_pose
            rows["t"].append(t)
            rows["pose"].append(mic.as_array())
            rows["tau"].append(hop.tracks.taus())
            rows["conf"].append(hop.tracks.confidences())
            rows["true"].append(ideal_tau(mic, positions, mics, FieldModel.NEAR))
            rows["twist"].append(hop.twist.as_array())
            rows["state"].append(hop.servo.decision.state.value)
            rows["reason"].append(hop.servo.decision.reason.value)
            detail = hop.servo.detail
            if estimator is not None:
                rows["ell"].append(estimator.distances.copy())
            if hop.servo.decision.state is ServoState.CONVERGED and converged_at is None:
                converged_at = t
        base.step(dt)
        try:
            source.set_mic_pose(base.mic_pose)
        except GeometryError as exc:
            failure = f"left the workspace: {exc}"
            break
        if converged_at is not None or (rows["t"] and rows["t"][-1] >= cfg.max_time_s):
            break
    position_error, heading_error = pose_errors(base.mic_pose, taught.pose)
    success = (
        not failure
        and position_error <= cfg.success_position_m
        and heading_error <= cfg.success_heading_deg
    )
    return LoopRun(
        times=np.array(rows["t"]),
        poses=np.array(rows["pose"]).reshape(-1, 3),
        taus=np.array(rows["tau"]),
        true_taus=np.array(rows["true"]),
        twists=np.array(rows["twist"]).reshape(-1, 3),
        states=tuple(rows["state"]),
        success=success,
        final_position_error_m=position_error,
        final_heading_error_deg=heading_error,
        converged_at_s=converged_at,
        failure=failure,
        distance_estimates=np.array(rows["ell"]) if rows["ell"] else None,
        reasons=tuple(rows["reason"]),
        confidences=np.array(rows["conf"]),
        final_detail=detail,
    )

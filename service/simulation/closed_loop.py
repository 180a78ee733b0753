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

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from adapters.config import SimBaseConfig
from adapters.sim_base import SimBase
from service.control.config import ControlConfig
from service.control.distance import DistanceEstimator, DistanceEstimatorConfig
from service.control.law import DofSelection, ServoLaw
from service.errors import GeometryError
from service.geometry import FieldModel, MicPair, directions_and_distances, ideal_tau
from service.kinematics import Mounting
from service.messages import FloatArray, Pose2D
from service.pipeline.pipeline import ServicePipeline
from service.pipeline.servo import ServoStage
from service.pipeline.supervisor import ServoState, Supervisor, SupervisorConfig
from service.scene import PoseConfig
from service.simulation.ideal import pose_errors
from service.sources.config import SimSourceConfig
from service.sources.sim_room import SimRoomSource
from service.tracking import Identity, TdoaConfig, TdoaTracker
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
    """tau* (n,) [s] measured in the room at ``pose``, and the true ell* (n,) [m] there."""

    pose: Pose2D
    tau_star: FloatArray
    tau_spread: FloatArray
    distance: FloatArray
    identity: Identity


@dataclass(frozen=True)
class LoopRun:
    """Per hop: times (T,) [s] since the end of identification, true mic poses (T, 3),
    measured tau (T, n) [s], their confidences (T, n), true near-field tau (T, n) [s], twists
    (T, 3), states (T,) and the supervisor's reasons (T,)."""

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


def _room(config: SimSourceConfig, start: Pose2D, hop: int) -> SimRoomSource:
    start_cfg = PoseConfig(x=start.x, y=start.y, theta_deg=math.degrees(start.theta))
    return SimRoomSource(config.model_copy(update={"start_pose": start_cfg, "block_size": hop}))


def _tracker(config: SimSourceConfig, tdoa: TdoaConfig) -> TdoaTracker:
    return TdoaTracker(tdoa, len(config.sources), config.mic_spacing, config.sample_rate)


def teach_home(room: SimSourceConfig, tdoa: TdoaConfig, home: Pose2D, teach_s: float) -> TaughtHome:
    """Identify the sources and measure tau* with the microphones held at ``home``."""
    source = _room(room, home, tdoa.gcc.hop)
    tracker = _tracker(room, tdoa)
    end = room.identification_s * len(room.sources) + teach_s
    phases = IdentificationPhases(tracker, room.identification_s, room.identification_gap_s)
    samples: list[FloatArray] = []
    while (block := source.read()) is not None and block.start_time < end:
        identifying = phases.advance(block)
        for tracks in tracker.push(block):
            if identifying is None:
                samples.append(tracks.taus())
    identity = tracker.identity_or_raise()
    median, spread, _ = taught_tau_star_of(samples, identity, tdoa.tracker.teach_max_jump_samples)
    _, ell = directions_and_distances(home, np.array([s.position for s in room.sources]))
    return TaughtHome(home, median, spread, ell, identity)


def _servo_stage(
    control: ControlConfig,
    taught: TaughtHome,
    mics: MicPair,
    settings: LoopSettings,
    true_distance,
    estimator: DistanceEstimator | None,
) -> ServoStage:
    model = settings.base.model
    law = ServoLaw.for_home(
        control,
        taught.tau_star,
        mics.max_tau,
        taught.distance,
        DofSelection.for_base(model, settings.mounting),
    )
    provider = {
        DistanceMode.TRUE: true_distance,
        DistanceMode.DESIRED: None,
        DistanceMode.ESTIMATED: (lambda: estimator.distances) if estimator else None,
    }[settings.distance_mode]
    supervisor = Supervisor(settings.supervisor)
    estimated = settings.distance_mode is DistanceMode.ESTIMATED
    return ServoStage(law, supervisor, settings.mounting, model, provider, estimated)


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
    mics = MicPair(room.mic_spacing)
    positions = np.array([s.position for s in room.sources])
    base = SimBase.at_mic_pose(start, cfg.base, mounting=cfg.mounting)
    estimator = None
    if cfg.distance_mode is DistanceMode.ESTIMATED:
        prior = DistanceEstimatorConfig(prior_m=float(np.mean(taught.distance)))
        estimator = DistanceEstimator(len(positions), prior)
    servo = _servo_stage(
        control,
        taught,
        mics,
        cfg,
        lambda: directions_and_distances(base.mic_pose, positions)[1],
        estimator,
    )
    pipeline = ServicePipeline(_tracker(room, tdoa), servo, room.identification_s, estimator,
                               room.identification_gap_s)
    source = _room(room, start, tdoa.gcc.hop)
    return _loop(source, pipeline, base, taught, positions, mics, cfg, estimator)


def _loop(source, pipeline, base, taught, positions, mics, cfg, estimator) -> LoopRun:
    id_end = source.schedule.identification_end_s
    rows: dict[str, list] = {k: [] for k in ("t", "pose", "tau", "conf", "true", "twist", "state",
                                                "reason", "ell")}
    converged_at, failure = None, ""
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
    )

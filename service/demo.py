"""The embedded default: simulated room + simulated kinematic base + Zenoh on loopback.

One process, three Zenoh sessions on 127.0.0.1 (a router on a free port, the base adapter and
the daemon as its clients): the home is taught in the room, then the daemon homes the base
through the real bus (twist out, odometry back into the room), as in the paper's Fig. 3 task.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from adapters.config import SimBaseConfig
from adapters.runner import AdapterRunner
from adapters.sim_base import SimBase
from service.beacons.config import BeaconsConfig
from service.bus import BusConfig, SessionMode, open_session
from service.config import (
    IdentificationConfig,
    MicrophonesConfig,
    ServiceConfig,
    beacons_in_room,
)
from service.daemon import run_daemon
from service.home import HomeFile
from service.kinematics import DriveModel
from service.lab import INSTALL_LAB, missing_lab
from service.messages import Pose2D
from service.pipeline.build import teach
from service.pipeline.supervisor import ServoState
from service.scene import DEFAULT_SCENE, PoseConfig, SceneConfig
from service.simulation.ideal import pose_errors
from service.simulation.safety import RunSafety, run_safety
from service.sources import RoomConfig, SimSourceConfig, make_source

IDENTIFY_SECONDS = 1.5
TEACH_SECONDS = 3.0
# beacons start with the simulation: their first second is a transient (reverberation
# building up in the room and in the matched filters' average), diluted over a longer teach
BEACON_TEACH_SECONDS = 6.0


@dataclass(frozen=True)
class DemoSettings:
    """absorption: wall energy absorption (the paper's reverberation), or ``rt60_s`` [s]
    instead; ``beacons``: the sources loop beacon codes and the service matched-filters them
    (no identification phase); max_time_s after start [s]."""

    absorption: float = 0.9
    rt60_s: float | None = None
    beacons: bool = False
    model: DriveModel = DriveModel.HOLONOMIC
    max_time_s: float = 60.0
    scene: SceneConfig = DEFAULT_SCENE
    out_dir: Path | None = None
    settle_s: float = 1.0
    router_port: int | None = None  # the router's port on 127.0.0.1; None: a free one


@dataclass
class DemoResult:
    converged: bool = False
    final_position_error_m: float = math.inf
    final_heading_error_deg: float = math.inf
    duration_s: float = 0.0
    trajectory: list[tuple[float, float, float, float]] = field(default_factory=list)
    states: dict[str, int] = field(default_factory=dict)
    zero_twists: int = 0
    twists: int = 0
    plot: Path | None = None
    home: HomeFile | None = None
    last: tuple[str, str, str] = ("no_audio", "no_audio", "")  # state, reason, detail
    safety: RunSafety | None = None

    def summary(self) -> dict[str, Any]:
        safety = self.safety
        return {
            "converged": self.converged,
            "final_position_error_m": self.final_position_error_m,
            "final_heading_error_deg": self.final_heading_error_deg,
            "duration_s": self.duration_s,
            "states": self.states,
            "plot": str(self.plot) if self.plot else None,
            "safety": None if safety is None else {
                "start_error_m": safety.start_error_m,
                "final_error_m": safety.final_error_m,
                "max_excursion_m": safety.max_excursion_m,
                "farther_than_start": safety.farther,
                "final_state": safety.final_state,
                "final_reason": safety.final_reason,
                "final_detail": safety.final_detail,
            },
        }


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def straight_ahead_start(scene: SceneConfig, distance_m: float = 0.8) -> PoseConfig:
    """A start ``distance_m`` behind the home along the base's heading (default mounting:
    forward = y_M), the pose from which a unicycle can home."""
    home = scene.home
    forward = math.radians(home.theta_deg + 90.0)
    return PoseConfig(
        x=home.x - distance_m * math.cos(forward),
        y=home.y - distance_m * math.sin(forward),
        theta_deg=home.theta_deg,
    )


def demo_config(settings: DemoSettings, port: int) -> ServiceConfig:
    scene = settings.scene
    start = scene.start if settings.model is DriveModel.HOLONOMIC else straight_ahead_start(scene)
    reverb = ({"absorption": settings.absorption} if settings.rt60_s is None
              else {"rt60_s": settings.rt60_s})
    room = SimSourceConfig(
        room=RoomConfig(size=scene.room_size, **reverb),
        start_pose=start,
        identification_s=IDENTIFY_SECONDS,
        realtime=True,
        block_size=512,
    )
    config = ServiceConfig(
        source=room,
        identification=IdentificationConfig(seconds_per_source=IDENTIFY_SECONDS),
        microphones=MicrophonesConfig(base_model=settings.model),
        bus=BusConfig(mode=SessionMode.CLIENT, connect=(f"tcp/127.0.0.1:{port}",)),
        beacons=BeaconsConfig(enabled=settings.beacons),
    )
    return beacons_in_room(config) if settings.beacons else config


def teach_in_room(config: ServiceConfig, home: Pose2D) -> HomeFile:
    """Teach with the microphones at the home, as fast as possible (not paced)."""
    at_home = PoseConfig(x=home.x, y=home.y, theta_deg=math.degrees(home.theta))
    room = config.source.model_copy(update={"start_pose": at_home, "realtime": False})
    with make_source(room) as source:
        seconds = BEACON_TEACH_SECONDS if config.beacons.enabled else TEACH_SECONDS
        return teach(config, source, seconds)


def run_demo(settings: DemoSettings, progress: Callable[[str], None] = print) -> DemoResult:
    port = settings.router_port or free_port()
    config = demo_config(settings, port)
    home = settings.scene.home.to_pose()
    result = DemoResult(home=teach_in_room(config, home))
    progress(f"taught the home: tau* = {np.round(np.array(result.home.tau_star_s) * 1e6, 1)} us")
    router = BusConfig(mode=SessionMode.ROUTER, listen=(f"tcp/127.0.0.1:{port}",))
    start = config.source.start_pose.to_pose()
    base = SimBase.at_mic_pose(start, SimBaseConfig(model=settings.model))
    stop = threading.Event()
    with (
        open_session(router),
        open_session(config.bus) as base_session,
        AdapterRunner(base_session, config.bus, base) as adapter,
    ):
        base_thread = threading.Thread(target=adapter.run, args=(stop,), daemon=True)
        base_thread.start()
        watcher = _Watcher(settings, base, home, stop, progress, result)
        try:
            with open_session(config.bus) as service_session:
                scene = {"home": {"x": home.x, "y": home.y, "theta": home.theta}}
                counters = run_daemon(config, result.home, stop, service_session, watcher.tick,
                                      scene=scene)
        finally:  # the base stops before its publishers are undeclared, on Ctrl-C too
            stop.set()
            base_thread.join(timeout=2.0)
    result.zero_twists, result.twists = counters.zero_twists, counters.twists_published
    result.final_position_error_m, result.final_heading_error_deg = pose_errors(base.mic_pose, home)
    result.converged = watcher.converged_at is not None
    result.duration_s = watcher.elapsed()
    positions = [(x, y) for _, x, y, _ in result.trajectory] + [(base.mic_pose.x,
                                                                 base.mic_pose.y)]
    result.safety = run_safety(start, home, positions, result.converged, *result.last)
    if settings.out_dir is not None:
        result.plot = _plot(result, settings, start, settings.out_dir, progress)
    return result


def _plot(result: DemoResult, settings: DemoSettings, start: Pose2D, out_dir: Path,
          progress: Callable[[str], None]) -> Path | None:
    """The trajectory PNG in ``out_dir``; None, said in one line, without matplotlib (a
    robot's install, without the laboratory extra)."""
    if "matplotlib" in missing_lab():
        progress(f"no trajectory plot: matplotlib is not installed ({INSTALL_LAB})")
        return None
    from service.plots import plot_demo_trajectory

    return plot_demo_trajectory(result, settings, start, out_dir)


class _Watcher:
    """Follows the demo from the publishing thread: progress lines, trajectory, stop rule."""

    def __init__(self, settings, base: SimBase, home: Pose2D, stop, progress, result) -> None:
        self.settings, self.base, self.home, self.stop = settings, base, home, stop
        self.progress, self.result = progress, result
        self.started = time.monotonic()
        self.converged_at: float | None = None
        self._next_line = 0.0

    def elapsed(self) -> float:
        return time.monotonic() - self.started

    def tick(self, hop: Any | None) -> None:
        t = self.elapsed()
        mic = self.base.mic_pose
        self.result.trajectory.append((t, mic.x, mic.y, mic.theta))
        if hop is None:
            return
        state = hop.servo.decision.state
        self.result.last = (state.value, hop.servo.decision.reason.value, hop.servo.detail)
        self.result.states[state.value] = self.result.states.get(state.value, 0) + 1
        position, heading = pose_errors(mic, self.home)
        if t >= self._next_line:
            self._next_line = t + 1.0
            self.progress(
                f"t={t:5.1f} s  {state.value:<11} {hop.servo.decision.reason.value:<15} "
                f"to home {position * 100:6.1f} cm {heading:5.1f} deg"
            )
        if state is ServoState.CONVERGED and self.converged_at is None:
            self.converged_at = t
        settled = self.converged_at is not None and t - self.converged_at >= self.settings.settle_s
        if settled or t >= self.settings.max_time_s:
            self.stop.set()

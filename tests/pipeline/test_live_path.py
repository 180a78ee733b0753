"""The live path, end to end and in real time: ``aural-servo run`` (a subprocess) captures
through PortAudio -> ALSA (pulse plugin) -> a PulseAudio server whose capture source is a pipe
(``tests.helpers.pulse``), and homes the simulated base on the loopback bus.

The test is the room: a writer subscribes to the base's pose on the bus and renders the
microphone signals for it with the product's room (``SimRoomSource``, the ``sim`` source, its
mic pose set by the daemon's own ``follow_base_pose``), paced by the wall clock a little
ahead of it. The room plays the solo slots of the service's identification schedule from the
daemon's first frame (the feeder starts when the daemon's record stream opens). Everything
runs at 48 kHz, the rate of the rooms' campaigns, whose room, sources and schedule these are
(at 16 kHz the tracker does not identify this scene's sources at RT60 150 ms).

The home is taught offline, in the same room at the home pose, by the campaigns' teaching
(``closed_loop.teach_home``): the live path delivers the rendered samples bit-exact (rounded
to int16), so teaching through it would give the same home and add its identification and
teaching seconds, in real time, to a suite at its limit; and ``aural-servo teach``'s
pipeline refuses this home at RT60 300 ms (no source tracked reliably enough).

RT60 150 ms: the daemon homes (within 5 cm and 2 deg). RT60 300 ms: it homes, or it ends
held with a reason; either way the robot never ends farther from home than it started.
Outcomes only: the room's render falling behind under load is counted and printed, not
asserted.
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
import zenoh

from adapters.runner import AdapterRunner
from adapters.sim_base import SimBase
from service.bus import BusConfig, SessionMode, key_layout, open_session
from service.bus.codec import decode_status
from service.config import IdentificationConfig, ServiceConfig, load_config
from service.daemon import follow_base_pose
from service.dsp.config import GccPhatConfig
from service.experiments.options import DEFAULT_SAMPLE_RATE
from service.experiments.setup import (
    FIG3_HOME,
    ROOM_IDENTIFICATION_GAP_S,
    ROOM_IDENTIFICATION_S,
    Reverb,
    Setup,
)
from service.home import save_home
from service.messages import Pose2D
from service.scene import PoseConfig
from service.simulation.closed_loop import teach_home
from service.simulation.ideal import pose_errors
from service.sources import SimSourceConfig
from service.sources.sim_room import SimRoomSource
from service.tracking import TdoaConfig
from tests.helpers.cli import stop_daemon
from tests.helpers.net import endpoint, free_port
from tests.helpers.pulse import HAVE_PULSE, NO_PULSE_REASON, PipeFeeder, PulseServer

pytestmark = [
    pytest.mark.zenoh,
    pytest.mark.timeout(240),
    pytest.mark.skipif(not HAVE_PULSE, reason=NO_PULSE_REASON),
]

RATE = DEFAULT_SAMPLE_RATE  # the campaigns' rate, 48 kHz: the device's, the room's [Hz]
BLOCK = RATE // 50  # the room renders 20 ms at a time [frames]
HOME = FIG3_HOME
START = Pose2D(HOME.x - 0.3, HOME.y - 0.2, HOME.theta - 0.1)  # 0.36 m and 5.7 deg off
N_SOURCES = 3
IDENTIFICATION_S = N_SOURCES * ROOM_IDENTIFICATION_S
TEACH_S = 2.0  # all sources together after identification, at the home [s]
SERVO_LIMIT_S = 15.0  # homing time allowed after identification [s]
RECORDING_TIMEOUT_S = 60.0  # bound on the daemon's start, until it records [s]
RIR_UPDATE_S = 0.2  # the writer's room recomputes its RIRs at most this often while moving
HOMED_M, HOMED_DEG = 0.05, 2.0


@pytest.fixture
def pulse(tmp_path: Path) -> Iterator[PulseServer]:
    server = PulseServer(tmp_path / "pulse", RATE)
    try:
        yield server
    finally:
        server.stop()


def room_config(rt60_s: float, pose: Pose2D, seed: int) -> SimSourceConfig:
    """The rooms' campaigns' room (``service.experiments.setup``: their sources and
    identification schedule) with the microphones at ``pose`` (mic frame)."""
    setup = Setup(reverb=Reverb(rt60_s=rt60_s), identification_s=ROOM_IDENTIFICATION_S,
                  identification_gap_s=ROOM_IDENTIFICATION_GAP_S, sample_rate=RATE)
    return setup.room_config(seed).model_copy(update={
        "start_pose": PoseConfig(x=pose.x, y=pose.y, theta_deg=math.degrees(pose.theta)),
        "rir_update_s": RIR_UPDATE_S, "block_size": BLOCK,
    })


def service_config(room: SimSourceConfig) -> ServiceConfig:
    """The service on ``room`` as the daemon's TOML configures it (the GCC window and band at
    the room's rate, as ``load_config`` scales them)."""
    return ServiceConfig(
        source=room,
        identification=IdentificationConfig(seconds_per_source=ROOM_IDENTIFICATION_S,
                                            gap_s=ROOM_IDENTIFICATION_GAP_S),
        tdoa=TdoaConfig(gcc=GccPhatConfig.for_sample_rate(room.sample_rate)),
    )


def daemon_toml(port: int) -> str:
    """The daemon's configuration: the live capture device ``testmic``, the same schedule."""
    return (
        f"n_sources = {N_SOURCES}\n"
        '[source]\ntype = "alsa"\ndevice = "testmic"\n'
        f"sample_rate = {RATE}\nblock_size = {BLOCK}\n"
        f"[identification]\nseconds_per_source = {ROOM_IDENTIFICATION_S}\n"
        f"gap_s = {ROOM_IDENTIFICATION_GAP_S}\n"
        f'[bus]\nmode = "client"\nconnect = ["{endpoint(port)}"]\n'
        f"connect_timeout_s = {RECORDING_TIMEOUT_S}\n"
    )


def int16_render(room: SimRoomSource) -> Callable[[], npt.NDArray[np.int16]]:
    """The room's next block as the pipe carries it: (block_size, 2) int16."""

    def render() -> npt.NDArray[np.int16]:
        block = room.read()
        assert block is not None  # no duration: the room plays on
        return np.clip(np.round(block.samples * 32768.0), -32768, 32767).astype(np.int16)

    return render


@dataclass
class LiveRun:
    """Mic-frame poses of the base (T, 3) [m, m, rad] sampled every 0.1 s, the daemon's
    statuses (state, reason, source counters) and the last one before it was stopped, whether
    it declared CONVERGED, the feeder's late writes, the daemon's exit code and log."""

    poses: npt.NDArray[np.float64]
    statuses: list[dict]
    last: dict
    converged: bool
    late: int
    returncode: int
    log: str


def run_live(tmp_path: Path, pulse: PulseServer, rt60_s: float) -> LiveRun:
    taught_room = room_config(rt60_s, HOME, seed=1)
    taught = teach_home(taught_room, service_config(taught_room).tdoa, HOME, TEACH_S)
    save_home(taught.home, tmp_path / "home.json")
    port = free_port()
    (tmp_path / "live.toml").write_text(daemon_toml(port))
    config = service_config(room_config(rt60_s, START, seed=100))
    live = load_config(tmp_path / "live.toml")  # the daemon's service is the one taught
    for section in ("identification", "tdoa", "microphones", "control", "supervisor"):
        assert getattr(live, section) == getattr(config, section), section
    room = SimRoomSource(config.source)
    statuses: list[dict] = []

    def on_status(sample: zenoh.Sample) -> None:
        statuses.append(decode_status(sample.payload.to_bytes()))

    router = BusConfig(mode=SessionMode.ROUTER, listen=(endpoint(port),), connect=())
    client = BusConfig(mode=SessionMode.CLIENT, connect=(endpoint(port),))
    base = SimBase.at_mic_pose(START)
    stop = threading.Event()
    feeder = PipeFeeder(pulse, int16_render(room))
    poses: list[tuple[float, float, float]] = []
    with (
        open_session(router) as session,
        open_session(client) as base_session,
        AdapterRunner(base_session, client, base) as adapter,
        follow_base_pose(session, config, room),
    ):
        listener = session.declare_subscriber(key_layout(config.bus).status, on_status)
        base_thread = threading.Thread(target=adapter.run, args=(stop,), daemon=True)
        base_thread.start()
        feeder.start()
        with (tmp_path / "daemon.log").open("wb") as log:
            daemon = subprocess.Popen(
                [sys.executable, "-m", "service", "run", "--config", str(tmp_path / "live.toml"),
                 "--home", str(tmp_path / "home.json")],
                env=pulse.env, stdout=subprocess.DEVNULL, stderr=log)
        try:
            deadline = time.monotonic() + RECORDING_TIMEOUT_S
            while feeder.started is None and daemon.poll() is None:
                assert time.monotonic() < deadline, "the daemon did not record in time"
                time.sleep(0.1)
            converged = False
            end = (feeder.started or 0.0) + IDENTIFICATION_S + SERVO_LIMIT_S
            while daemon.poll() is None and time.monotonic() < end and not converged:
                poses.append(base.mic_pose.as_array())
                converged = any(s.get("state") == "converged" for s in statuses[-5:])
                time.sleep(0.1)
            last = statuses[-1] if statuses else {}
        finally:
            stop_daemon(daemon)
            stop.set()
            base_thread.join(5.0)
            listener.undeclare()
            feeder.stop()
    poses.append(base.mic_pose.as_array())
    return LiveRun(np.array(poses), statuses, last, converged, feeder.late, daemon.returncode,
                   (tmp_path / "daemon.log").read_text())


def outcome(run: LiveRun) -> tuple[float, float, float, float]:
    """(start distance, final distance, largest distance from home [m], final heading error
    [deg]), printed for the report."""
    final = Pose2D(*run.poses[-1])
    distances = np.hypot(run.poses[:, 0] - HOME.x, run.poses[:, 1] - HOME.y)
    start = math.hypot(START.x - HOME.x, START.y - HOME.y)
    position, heading = pose_errors(final, HOME)
    print(f"start {start:.3f} m, final {position:.3f} m {heading:.2f} deg, max "
          f"{distances.max():.3f} m, converged {run.converged}, last status "
          f"{run.last.get('state')}/{run.last.get('reason')}, feeder late writes {run.late}")
    return start, position, float(distances.max()), heading


def check_live_path(run: LiveRun) -> None:
    """The daemon ran on the live device throughout: identified, served, stopped cleanly."""
    assert run.returncode == 0, run.log
    assert run.statuses, run.log
    assert any(s.get("state") == "identifying" for s in run.statuses), run.log
    stats = run.last.get("source_stats", {})
    assert stats.get("device_losses") == 0, stats


@pytest.mark.slow
def test_the_daemon_homes_through_pulseaudio_at_rt60_150_ms(tmp_path: Path,
                                                           pulse: PulseServer) -> None:
    run = run_live(tmp_path, pulse, 0.15)
    check_live_path(run)
    _, position, _, heading = outcome(run)
    assert run.converged, run.last
    assert position <= HOMED_M and heading <= HOMED_DEG


@pytest.mark.slow
def test_at_rt60_300_ms_it_homes_or_holds_and_never_ends_farther(tmp_path: Path,
                                                                 pulse: PulseServer) -> None:
    run = run_live(tmp_path, pulse, 0.3)
    check_live_path(run)
    start, position, _, heading = outcome(run)
    assert position < start
    homed = position <= HOMED_M and heading <= HOMED_DEG
    held = run.last.get("state") == "hold" and bool(run.last.get("reason"))
    assert homed or held, run.last

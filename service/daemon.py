"""The daemon: source -> pipeline -> Zenoh twist and status, until stopped.

With a simulated-room source the room's microphones follow the base's pose published on the
bus (``<ns>/odom``), which closes the loop through the real bus, as on a robot.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import zenoh

from service.bus import StatusPublisher, TwistPublisher, declare_liveliness, key_layout
from service.bus.codec import decode_odometry
from service.config import ServiceConfig
from service.errors import AuralServoError
from service.home import HomeFile
from service.logs import PeriodTimer
from service.pipeline.build import open_pipeline
from service.pipeline.runner import PipelineRunner, RunnerCounters
from service.pipeline.schedule import scheduled_identification
from service.sources import SimSourceConfig
from service.sources.level import LevelMeter
from service.sources.sim_room import SimRoomSource

log = logging.getLogger("aural_servo.daemon")

# counters that get a WARNING when they grew since the last metrics line
GROWTH_WARNINGS = {
    "blocks_dropped": "audio blocks dropped",  # the runner's queue was full
    "overflows": "capture overflows",  # the device flagged input overflow
    "dropped_frames": "capture frames lost",  # the capture ring was full or the device away
}


@contextlib.contextmanager
def follow_base_pose(
    session: zenoh.Session, config: ServiceConfig, room: SimRoomSource
) -> Iterator[None]:
    """Move the simulated room's microphones with the base pose received on the bus."""
    mounting = config.microphones.mounting()

    def on_odometry(sample: zenoh.Sample) -> None:
        try:
            pose, _, _ = decode_odometry(sample.payload.to_bytes())
            room.set_mic_pose(mounting.mic_pose(pose))
        except (AuralServoError, ValueError) as exc:
            log.warning("ignored a base pose: %s", exc)

    subscriber = session.declare_subscriber(key_layout(config.bus).odom, on_odometry)
    try:
        yield
    finally:
        subscriber.undeclare()


class RunLog:
    """The daemon's log lines about a run, written by ``tick`` from the caller's thread (never
    from the capture thread or an audio callback): every ``period_s`` [s] whatever the state,
    a ``metrics`` line (the status being published, with the runner's and the source's
    counters) and a WARNING for each of ``GROWTH_WARNINGS`` that grew since the last one
    (dropped blocks, device overflows, lost frames); a WARNING once when the capture device is
    lost and an INFO line once when hops resume after that; ``finish`` writes the last metrics
    line when the run has ended."""

    def __init__(self, runner: PipelineRunner, period_s: float = 5.0) -> None:
        self._runner = runner
        self._metrics = PeriodTimer(period_s)
        self._counts: dict[str, int] = {}  # GROWTH_WARNINGS' counters at the last metrics line
        self._losses = 0  # device_losses seen (the runner counts one per outage)
        self._lost_since: float | None = None  # monotonic time [s] the outage was seen
        self._lost_counts = (0, 0)  # (blocks_in, hops) when it was seen

    def tick(self, result: Any | None) -> None:
        """Called at each publication tick with the fresh hop result (None: none fresh)."""
        self._watch_device()
        if self._metrics.due():
            self._log_metrics(result)

    def finish(self) -> None:
        """After the run: the last metrics line (the run's final status) and its warnings."""
        self._watch_device()
        self._log_metrics(None)

    def _watch_device(self) -> None:
        c = self._runner.counters
        if c.device_losses > self._losses:  # a new outage; its message is written first
            self._losses = c.device_losses
            self._lost_counts = (c.blocks_in, c.hops)
            self._lost_since = time.monotonic()
            fields = {"error": c.last_source_error, "device_losses": c.device_losses}
            log.warning("capture device lost", extra={"fields": fields})
            return
        blocks, hops = self._lost_counts
        if self._lost_since is not None and c.blocks_in > blocks and c.hops > hops:
            outage_s = round(time.monotonic() - self._lost_since, 3)
            fields = {"outage_s": outage_s, "device_losses": c.device_losses}
            log.info("capture resumed", extra={"fields": fields})
            self._lost_since = None

    def _log_metrics(self, result: Any | None) -> None:
        status = self._runner.status(result)
        log.info("metrics", extra={"fields": status})
        # the device's own counters ("source_stats") when the source has them
        counts = {**status.get("source_stats", {}), **status["runner"]}
        for key in GROWTH_WARNINGS.keys() & counts.keys():
            count = counts[key]
            if count > self._counts.get(key, 0):
                fields = {"new": count - self._counts.get(key, 0), key: count}
                log.warning(GROWTH_WARNINGS[key], extra={"fields": fields})
                self._counts[key] = count


def known_scene(config: ServiceConfig, home: HomeFile) -> dict[str, Any]:
    """What every status carries besides the hop: tau* and its spread per source [s] and, for a
    simulated room, the room's size and the sources' positions (world frame [m])."""
    known: dict[str, Any] = {
        "tau_star_s": list(home.tau_star_s),
        "tau_spread_s": list(home.tau_spread_s),
    }
    if isinstance(config.source, SimSourceConfig):
        known["scene"] = {
            "room_size_m": list(config.source.room.size[:2]),
            "sources": [list(s.position) for s in config.source.sources],
        }
    return known


def status_sender(
    publish: Callable[[dict[str, Any]], None],
    meter: LevelMeter,
    config: ServiceConfig,
    home: HomeFile,
    scene: dict[str, Any] | None = None,
) -> Callable[[dict[str, Any]], None]:
    """The runner's status callback: its body, with the input level per channel (``meter``),
    tau* and ``known_scene`` (``scene`` added to the latter), handed to ``publish``."""
    known = known_scene(config, home)
    if scene:
        known["scene"] = {**known.get("scene", {}), **scene}
    return lambda body: publish({**body, "input": meter.levels(), **known})


def run_daemon(
    config: ServiceConfig,
    home: HomeFile,
    stop: threading.Event,
    session: zenoh.Session,
    on_tick: Callable[[Any | None], None] | None = None,
    metrics_period_s: float = 5.0,
    scene: dict[str, Any] | None = None,
) -> RunnerCounters:
    """Serve until ``stop`` is set or the source ends; the last twist sent is zero. The run's
    log lines (see RunLog) come every ``metrics_period_s`` [s]. A status goes out at every
    publication tick (``supervisor.publish_rate_hz``) with the input level per channel, tau*
    and ``known_scene``; ``scene`` adds to the latter (e.g. the home pose of a simulation)."""
    with (
        TwistPublisher(session, config.bus) as twists,
        StatusPublisher(session, config.bus) as status,
        open_pipeline(config, home, hold_on_contradiction=True) as (captured, pipeline),
        scheduled_identification(config, captured, session, stop) as source,
    ):
        token = declare_liveliness(session, key_layout(config.bus).service_alive)
        meter = LevelMeter(source)
        publish_status = status_sender(status.publish, meter, config, home, scene)
        runner = PipelineRunner(meter, pipeline, twists.publish, publish_status,
                                config.supervisor, status_every=1)
        run_log = RunLog(runner, metrics_period_s)

        def tick(result: Any | None) -> None:
            run_log.tick(result)
            if on_tick is not None:
                on_tick(result)

        follow = (
            follow_base_pose(session, config, source)
            if isinstance(source, SimRoomSource)
            else contextlib.nullcontext()
        )
        try:
            with follow:
                log.info("serving", extra={"fields": {"source": config.source.type}})
                counters = runner.run(stop, tick)
            counters.refused = pipeline.contradiction
            run_log.finish()
        finally:
            token.undeclare()
    log.info("stopped", extra={"fields": {"reason": counters.end_reason}})
    return counters

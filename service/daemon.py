"""The daemon: source -> pipeline -> Zenoh twist and status, until stopped.

With a simulated-room source the room's microphones follow the base's pose published on the
bus (``<ns>/odom``), which closes the loop through the real bus, as on a robot.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable, Iterator
from typing import Any

import zenoh

from service.bus import StatusPublisher, TwistPublisher, declare_liveliness, key_layout
from service.bus.codec import decode_odometry
from service.config import ServiceConfig
from service.errors import AuralServoError
from service.home import HomeFile
from service.logs import MetricsLogger
from service.pipeline.build import build_pipeline
from service.pipeline.runner import PipelineRunner, RunnerCounters
from service.sources import make_source
from service.sources.sim_room import SimRoomSource

log = logging.getLogger("aural_servo.daemon")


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


def run_daemon(
    config: ServiceConfig,
    home: HomeFile,
    stop: threading.Event,
    session: zenoh.Session,
    on_tick: Callable[[Any | None], None] | None = None,
) -> RunnerCounters:
    """Serve until ``stop`` is set or the source ends; the last twist sent is zero."""
    metrics = MetricsLogger(log)
    with (
        TwistPublisher(session, config.bus) as twists,
        StatusPublisher(session, config.bus) as status,
        make_source(config.source) as source,
    ):
        token = declare_liveliness(session, key_layout(config.bus).service_alive)
        pipeline = build_pipeline(config, home)
        runner = PipelineRunner(source, pipeline, twists.publish, status.publish, config.supervisor)

        def tick(result: Any | None) -> None:
            if result is not None:
                metrics.maybe_log(runner.status(result))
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
        finally:
            token.undeclare()
    log.info("stopped", extra={"fields": {"reason": counters.end_reason}})
    return counters

"""``aural-servo run --config C --home H``: the daemon, with any source type."""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from service.cli.common import (
    add_config_argument,
    add_logging_arguments,
    config_from_args,
    setup_from_args,
    stop_on_signals,
)
from service.errors import AuralServoError, ConfigError, HomeFileError

if TYPE_CHECKING:
    import zenoh

    from service.bus import BusConfig
    from service.config import ServiceConfig
    from service.home import HomeFile
    from service.sources import SourceConfig

log = logging.getLogger("aural_servo.cli")

NO_BASE_GRACE_S = 3.0  # a base on the bus matches the twist key within this [s] of serving


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("run", help="run the daemon: audio in, twist out on Zenoh")
    add_config_argument(parser, required=True)
    parser.add_argument("--home", type=Path, required=True, help="home file from 'teach'")
    add_logging_arguments(parser)
    parser.set_defaults(handler=handle)


def check_source(source: SourceConfig) -> str:
    """Find what ``source`` reads, as the daemon will open it, and say what it is: the audio
    file (opened and closed again), the capture device (its PortAudio name) or the simulated
    room (not built here: that takes seconds, and it cannot be missing). SourceError when the
    file or the device is not there."""
    if source.type == "wav":
        from service.sources.wav import WavSource

        with WavSource(source) as wav:
            return f"{wav.path}: {wav.file_info}, {wav.file_sample_rate} Hz"
    if source.type == "alsa":
        from service.sources.alsa import resolve_input_device

        return f"capture device {resolve_input_device(source.device)!r}"
    return f"simulated room, {len(source.sources)} sources"


def check_paced(source: SourceConfig) -> None:
    """ConfigError unless ``source`` delivers its audio at real time, as the daemon needs: a
    file or a simulated room read as fast as possible fills the runner's queue, which drops
    the oldest blocks (most of the audio), while the base moves in real time."""
    if source.type != "alsa" and not source.realtime:
        raise ConfigError(
            f"source.realtime is false: run plays a {source.type} source at real time only "
            "(set source.realtime = true); to analyse a recording as fast as possible, use "
            "aural-servo replay"
        )


def check_block_spacing(config: ServiceConfig, origin: str) -> None:
    """ConfigError when the source's blocks come further apart than half the audio timeout:
    a block brings its hops at once, and the last of them goes stale before the next block,
    so the twist would drop to zero between blocks while the robot is driven (the
    configuration's own check covers the hops, ``config._check_audio_timeout``). The error
    starts with where the values came from: an environment variable, else ``origin``."""
    from service.config import blame

    block_s = config.source.block_size / config.source.sample_rate
    timeout_s = config.supervisor.audio_timeout_s
    if timeout_s < 2 * block_s:
        where = blame(origin, ("source", "block_size"), ("supervisor", "audio_timeout_s"))
        raise ConfigError(
            f"{where}: supervisor.audio_timeout_s ({timeout_s:g} s) is shorter than two blocks of "
            f"source.block_size ({config.source.block_size} frames = {block_s * 1e3:g} ms at "
            f"{config.source.sample_rate} Hz): the twist would drop to zero between blocks "
            "(use smaller blocks or a longer timeout)"
        )


def check_home(config: ServiceConfig, home: HomeFile, origin: str) -> None:
    """HomeFileError starting with ``origin`` (the file's path) when the home cannot serve
    ``config``: other sources, spacing or rate, or, with ``identification.from_home``, stored
    identities the tracker rejects (loaded the way build_pipeline loads them)."""
    from service.pipeline.build import band_coded, build_tracker

    mics = config.microphones
    home.check_matches(
        mics.spacing_m, config.source.sample_rate, config.source_count(), origin=origin,
        speed_of_sound=mics.speed_of_sound,
    )
    if not config.identification.from_home or band_coded(config):
        return  # no identity is read from the file
    if not home.identity:
        raise HomeFileError(
            f"{origin}: identification.from_home is set but the home file has no identity data"
        )
    tracker = build_tracker(config)  # a configuration error is not the home file's
    try:
        tracker.load_identity(home.identity)
    except AuralServoError as exc:
        raise HomeFileError(f"{origin}: {exc}") from exc


class BaseWatch:
    """The daemon's tick callback that logs one warning if nothing subscribes to the twist key
    NO_BASE_GRACE_S [s] after serving starts: no base adapter (``aural-servo base``, a ROS
    bridge) is alive, so the twists go nowhere. The daemon keeps serving; a base may come
    later. Whether a subscriber exists is Zenoh's matching status of a publisher on the key
    (declared, never put to); ``close()`` undeclares it."""

    def __init__(self, session: zenoh.Session, bus: BusConfig) -> None:
        from service.bus import key_layout

        self.key = key_layout(bus).cmd_vel
        self._probe = session.declare_publisher(self.key)
        self._check_at: float | None = None  # monotonic time [s]; inf once checked

    def tick(self, _result: object) -> None:
        """Called by the daemon at each publishing tick (its hop result is not needed)."""
        now = time.monotonic()
        if self._check_at is None:
            self._check_at = now + NO_BASE_GRACE_S
        if now < self._check_at:
            return
        self._check_at = math.inf
        if not self._probe.matching_status.matching:
            log.warning(
                "no base is alive on the bus: nothing subscribes to %s, so the twists go "
                "nowhere (start one, e.g. 'aural-servo base --sim', or the ROS bridge)",
                self.key,
            )

    def close(self) -> None:
        self._probe.undeclare()


def handle(args: argparse.Namespace) -> int:
    from service.bus import open_session
    from service.daemon import run_daemon
    from service.home import load_home
    from service.pipeline.runner import FAILED_REASONS

    setup_from_args(args)
    config = config_from_args(args)
    home = load_home(args.home)
    check_home(config, home, str(args.home))
    # before the bus: a client may wait long for its router, and a missing file or device is
    # a user mistake to report at once (the daemon opens the source again)
    check_source(config.source)
    check_paced(config.source)
    check_block_spacing(config, str(args.config))
    # the handlers go in once the session is open: while a client waits for its router,
    # Ctrl-C (exit 130) and SIGTERM must end the process at once (nothing was published yet),
    # and the daemon's handlers only set an event that the wait does not look at
    with open_session(config.bus) as session:
        stop = stop_on_signals()
        watch = BaseWatch(session, config.bus)
        try:
            counters = run_daemon(config, home, stop, session, watch.tick)
        finally:
            watch.close()
    log.info(
        "summary",
        extra={
            "fields": {
                "hops": counters.hops,
                "blocks_dropped": counters.blocks_dropped,
                "twists": counters.twists_published,
                "end": counters.end_reason,
                "errors": counters.errors,
            }
        },
    )
    if counters.end_reason in FAILED_REASONS:  # the robot was stopped; say why in one line
        detail = counters.errors[-1] if counters.errors else counters.end_reason
        print(f"aural-servo run: error: {counters.end_reason}: {detail}", file=sys.stderr)
    elif counters.refused:  # it held the whole run: the configuration contradicts the audio
        print(f"aural-servo run: error: identification: {counters.refused}", file=sys.stderr)
        return 1
    return 0 if counters.end_reason in ("stopped", "end_of_stream") else 1

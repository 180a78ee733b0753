"""``aural-servo speaker --config C --index K [--device D]``: a speaker node.

It plays source K on a playback device and announces itself with the liveliness token
``<ns>/alive/speaker/<K>`` until SIGINT or SIGTERM. In beacon mode it loops source K's beacon
(the samples of ``aural-servo beacons``'s ``source_K.wav``), which does not depend on the
service nor on the bus: it plays from the start, while the node waits for its router, and on
when the router or the service goes away. In unknown-signal mode it plays source K's noise
(``speaker.noise_loop``) following the identification schedule the service publishes
(``pipeline.schedule``), silent without one: before the first, and from when the service's
token disappears until the service publishes a new one.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import threading
import time
from typing import TYPE_CHECKING

from service.cli.common import (
    add_config_argument,
    add_logging_arguments,
    config_from_args,
    positive_int,
    setup_from_args,
    signals_set,
)
from service.errors import ConfigError, SourceError

if TYPE_CHECKING:
    import zenoh

    from service.beacons.speaker import LoopPlayer
    from service.config import ServiceConfig
    from service.pipeline.schedule import IdentificationSchedule


# a schedule starting more than SCHEDULE_LEAD_S plus this ahead of this machine's clock (or,
# just published, less than SCHEDULE_LEAD_S minus this) tells that the clocks disagree [s]: a
# publication takes milliseconds to arrive
CLOCK_SKEW_S = 0.1


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "speaker",
        help="play source K on a playback device and announce it on the bus: its beacon, "
        "looped (beacon mode), or its noise on the service's identification schedule",
    )
    add_config_argument(parser, required=True)
    parser.add_argument("--index", type=positive_int, required=True, metavar="K",
                        help="the source this loudspeaker is, 1 .. n_sources")
    parser.add_argument(
        "--device",
        help="playback device: a name substring or an index as PortAudio lists them "
        "(python -m sounddevice); default: the system's default output",
    )
    add_logging_arguments(parser)
    parser.set_defaults(handler=handle, log_level="warning", plain_logs=True)


def device_argument(text: str | None) -> str | int | None:
    """``--device`` as sounddevice takes it: an index when all digits, else a name."""
    return int(text) if text is not None and text.isdecimal() else text


def handle(args: argparse.Namespace) -> int:
    from service.beacons.speaker import resolve_output_device

    setup_from_args(args)
    config = config_from_args(args)
    k, count = args.index, config.source_count()
    if k > count:
        raise ConfigError(f"--index {k}: this configuration has {count} sources (1 .. {count})")
    device = resolve_output_device(device_argument(args.device))
    # SIGTERM as Ctrl-C until the node is announced: it also ends the wait for a router that
    # is not up yet, and the player is closed on the way out (exit 130)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    if config.beacons.enabled:
        return _beacon(config, k, device)
    return _scheduled(config, k, device)


def _beacon(config: ServiceConfig, k: int, device: str) -> int:
    """Loop source ``k``'s beacon on ``device`` until a signal."""
    from service.beacons.files import beacon_period
    from service.beacons.speaker import LoopPlayer

    rate, beacons = config.source.sample_rate, config.beacons
    wake = threading.Event()  # a signal, or the stream ended by itself
    with LoopPlayer(beacon_period(config, k - 1), device, rate, wake.set) as player:
        print(f"speaker {k}: looping its beacon ({beacons.family.value}, period "
              f"{beacons.period_samples} samples = {beacons.period_samples / rate * 1e3:g} ms, "
              f"{beacons.level_dbfs:g} dBFS RMS) on {device!r}, output latency "
              f"{player.latency_s * 1e3:.0f} ms", flush=True)
        _announce(config, k, wake)
        _check_playing(player, device)
    print(f"speaker {k}: stopped ({player.underflows} underflows)", flush=True)
    return 0


def _scheduled(config: ServiceConfig, k: int, device: str) -> int:
    """Play source ``k``'s noise on the service's schedules until a signal."""
    from service.beacons.speaker import NOISE_LOOP_S, SchedulePlayer, noise_loop
    from service.bus import open_session
    from service.pipeline.schedule import ScheduleFollower

    rate = config.source.sample_rate
    wake = threading.Event()  # a signal, or the stream ended by itself
    with SchedulePlayer(noise_loop(config, k), k, device, rate, wake.set) as player:
        print(f"speaker {k}: unknown-signal mode: its noise ({NOISE_LOOP_S:g} s looped) on "
              f"{device!r}, output latency {player.latency_s * 1e3:.0f} ms, silent until the "
              "service publishes its identification schedule", flush=True)

        def on_change(schedule: IdentificationSchedule | None, published: bool) -> None:
            player.follow(schedule)
            print(schedule_lines(schedule, k, time.time_ns(), published), flush=True)

        with open_session(config.bus) as session, ScheduleFollower(session, config.bus,
                                                                    on_change) as follower:
            follower.query()
            _announce(config, k, wake, session)
        _check_playing(player, device)
    print(f"speaker {k}: stopped ({player.underflows} underflows)", flush=True)
    return 0


def schedule_lines(schedule: IdentificationSchedule | None, k: int, now_ns: int,
                   published: bool = False) -> str:
    """What speaker ``k`` says when it takes ``schedule`` (None: withdrawn) at UNIX time
    ``now_ns`` [ns]: one line, and a second when the start is further ahead than the service
    puts it (``SCHEDULE_LEAD_S``: this machine's clock is behind the service's) or, for one
    just ``published`` (not a query's answer, which may be under way), nearer (ahead)."""
    from service.pipeline.schedule import SCHEDULE_LEAD_S

    if schedule is None:
        return f"speaker {k}: silent (the service withdrew its schedule or went away)"
    ahead_s = (schedule.start_ns - now_ns) / 1e9
    slots = [p + 1 for p, i in enumerate(schedule.order) if i == k]
    solo = f"solo slot {slots[0]} of {len(schedule.order)}, then " if slots else ""
    line = (f"speaker {k}: following schedule {schedule.schedule_id}: {solo}all together, "
            f"{ahead_s:.2f} s from now")
    skew_s = ahead_s - SCHEDULE_LEAD_S  # > 0: this clock is behind the service's
    if skew_s > CLOCK_SKEW_S or (published and skew_s < -CLOCK_SKEW_S):
        line += (f"\nspeaker {k}: WARNING this machine's clock is at least {abs(skew_s):.1f} s "
                 f"{'behind' if skew_s > 0 else 'ahead of'} the service's: it plays the "
                 f"schedule that much {'late' if skew_s > 0 else 'early'} (keep the machines' "
                 "clocks in step, e.g. with NTP)")
    return line


def _announce(config: ServiceConfig, k: int, wake: threading.Event,
              session: zenoh.Session | None = None) -> None:
    """Hold speaker ``k``'s liveliness token (on ``session``, else on a session opened here)
    until ``wake`` is set (a signal, or the stream ended)."""
    from service.bus import declare_liveliness, key_layout, open_session

    key = key_layout(config.bus).speaker_alive(k)
    opened = open_session(config.bus) if session is None else contextlib.nullcontext(session)
    with opened as bus_session, signals_set(wake):
        token = declare_liveliness(bus_session, key)
        print(f"speaker {k}: announced as {key}", flush=True)
        wake.wait()
        token.undeclare()


def _check_playing(player: LoopPlayer, device: str) -> None:
    """SourceError when the stream ended by itself (the device went away)."""
    if not player.active:
        raise SourceError(f"playback device {device!r} stopped playing by itself (the "
                          "device went away)")

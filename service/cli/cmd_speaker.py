"""``aural-servo speaker --config C --index K [--device D]``: a speaker node.

It loops source K's beacon (the samples of ``aural-servo beacons``'s ``source_K.wav``) on a
playback device and announces itself with the liveliness token ``<ns>/alive/speaker/<K>``
until SIGINT or SIGTERM. The beacon does not depend on the service nor on the bus: it plays
from the start, while the node waits for its router, and on when the router or the service
goes away.
"""

from __future__ import annotations

import argparse
import signal
import threading

from service.cli.common import (
    add_config_argument,
    add_logging_arguments,
    config_from_args,
    positive_int,
    setup_from_args,
)
from service.errors import ConfigError, SourceError


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "speaker",
        help="loop source K's beacon on a playback device and announce it on the bus "
        "(beacon mode)",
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
    from service.beacons.files import beacon_period
    from service.beacons.speaker import LoopPlayer, resolve_output_device
    from service.bus import declare_liveliness, key_layout, open_session
    from service.cli.cmd_base import stop_on_signals

    setup_from_args(args)
    config = config_from_args(args)
    k, count = args.index, config.source_count()
    if not config.beacons.enabled:
        raise ConfigError(
            f"{args.config}: [beacons] enabled is false: a speaker node plays beacons only; in "
            "unknown-signal mode play each source's sound following the service's "
            "identification schedule"
        )
    if k > count:
        raise ConfigError(f"--index {k}: this configuration has {count} sources (1 .. {count})")
    rate, beacons = config.source.sample_rate, config.beacons
    device = resolve_output_device(device_argument(args.device))
    key = key_layout(config.bus).speaker_alive(k)
    # SIGTERM as Ctrl-C until the node is announced: it also ends the wait for a router that
    # is not up yet, and the player is closed on the way out (exit 130)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    wake = threading.Event()  # a signal, or the stream ended by itself
    with LoopPlayer(beacon_period(config, k - 1), device, rate, wake.set) as player:
        print(f"speaker {k}: looping its beacon ({beacons.family.value}, period "
              f"{beacons.period_samples} samples = {beacons.period_samples / rate * 1e3:g} ms, "
              f"{beacons.level_dbfs:g} dBFS RMS) on {device!r}, output latency "
              f"{player.latency_s * 1e3:.0f} ms", flush=True)
        with open_session(config.bus) as session, stop_on_signals(wake):
            token = declare_liveliness(session, key)
            print(f"speaker {k}: announced as {key}", flush=True)
            wake.wait()
            token.undeclare()
        if not player.active:
            raise SourceError(f"playback device {device!r} stopped playing by itself (the "
                              "device went away)")
    print(f"speaker {k}: stopped ({player.underflows} underflows)", flush=True)
    return 0

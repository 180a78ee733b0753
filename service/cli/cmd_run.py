"""``aural-servo run --config C --home H``: the daemon, with any source type."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from service.cli.common import (
    add_config_argument,
    add_logging_arguments,
    config_from_args,
    setup_from_args,
    stop_on_signals,
)

log = logging.getLogger("aural_servo.cli")


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("run", help="run the daemon: audio in, twist out on Zenoh")
    add_config_argument(parser, required=True)
    parser.add_argument("--home", type=Path, required=True, help="home file from 'teach'")
    add_logging_arguments(parser)
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from service.bus import open_session
    from service.daemon import run_daemon
    from service.home import load_home
    from service.pipeline.runner import FAILED_REASONS

    setup_from_args(args)
    config = config_from_args(args)
    home = load_home(args.home)
    mics = config.microphones
    home.check_matches(
        mics.spacing_m, config.source.sample_rate, config.source_count(), origin=str(args.home)
    )
    # the handlers go in once the session is open: while a client waits for its router,
    # Ctrl-C (exit 130) and SIGTERM must end the process at once (nothing was published yet),
    # and the daemon's handlers only set an event that the wait does not look at
    with open_session(config.bus) as session:
        stop = stop_on_signals()
        counters = run_daemon(config, home, stop, session)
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
    return 0 if counters.end_reason in ("stopped", "end_of_stream") else 1

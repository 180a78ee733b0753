"""``aural-servo teach --config C --out home.json``: record tau* with the robot at the home."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from service.cli.common import (
    add_config_argument,
    add_logging_arguments,
    check_output_file,
    config_from_args,
    finite_float,
    setup_from_args,
)
from service.errors import ConfigError

if TYPE_CHECKING:
    from service.config import ServiceConfig
    from service.sources import FrameSource


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "teach", help="identify the sources and record the home TDOAs (robot at the home)"
    )
    add_config_argument(parser, required=True)
    parser.add_argument("--out", type=Path, required=True, help="home file to write (JSON)")
    parser.add_argument(
        "--seconds",
        type=float,
        default=5.0,
        help="seconds of all sources together after identification (default 5)",
    )
    parser.add_argument(
        "--sim-home",
        nargs=3,
        type=finite_float,
        metavar=("X", "Y", "THETA_DEG"),
        help="simulated room only: hold its microphones at this mic-frame pose (the home) "
        "and render as fast as possible, instead of the configured start pose",
    )
    add_logging_arguments(parser)
    parser.set_defaults(handler=handle, log_level="warning", plain_logs=True)


def _at_sim_home(config, pose: list[float]):  # -> ServiceConfig
    from service.scene import PoseConfig
    from service.sources import SimSourceConfig

    if not isinstance(config.source, SimSourceConfig):
        raise ConfigError("--sim-home needs a simulated-room source (source.type = 'sim')")
    home = PoseConfig(x=pose[0], y=pose[1], theta_deg=pose[2])
    source = config.source.model_copy(update={"start_pose": home, "realtime": False})
    return config.model_copy(update={"source": source})


@contextlib.contextmanager
def _speaker_schedule(config: ServiceConfig, source: FrameSource) -> Iterator[FrameSource]:
    """``source`` as teaching hears it: with ``identification.speakers = "bus"``, on a bus
    session where the service is announced, from the start of the schedule it publishes for
    the speaker nodes (``pipeline.schedule``)."""
    from service.bus import open_session
    from service.pipeline.schedule import scheduled_identification, speakers_on_the_bus

    if not speakers_on_the_bus(config):
        yield source
        return
    with (open_session(config.bus) as session,
          scheduled_identification(config, source, session, announce=True) as heard):
        yield heard


def handle(args: argparse.Namespace) -> int:
    from service.home import save_home
    from service.pipeline.build import build_tracker, check_enough_sources, teach
    from service.pipeline.schedule import speakers_on_the_bus
    from service.sources import make_source

    setup_from_args(args)
    if not args.seconds > 0:
        raise ConfigError(f"--seconds must be positive, got {args.seconds}")
    config = config_from_args(args)
    if args.sim_home is not None:
        config = _at_sim_home(config, args.sim_home)
    check_output_file(args.out, "--out")  # before teaching, which takes seconds to minutes
    if speakers_on_the_bus(config):
        # teach() builds its tracker before it reads: built here first (the layout checked,
        # the per-hop code compiled or loaded: seconds), teaching reads as soon as the
        # schedule is out, long before its start (pipeline.schedule.SCHEDULE_LEAD_S)
        check_enough_sources(config)
        build_tracker(config)
    with make_source(config.source) as source, _speaker_schedule(config, source) as heard:
        home = teach(config, heard, args.seconds)
    save_home(home, args.out)
    taus = ", ".join(
        f"{t * 1e6:.1f} +- {s * 1e6:.1f}"
        for t, s in zip(home.tau_star_s, home.tau_spread_s, strict=True)
    )
    print(
        f"home written to {args.out}: tau* [us] = {taus}; condition number "
        f"{home.condition_number:.1f}"
    )
    return 0

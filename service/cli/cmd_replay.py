"""``aural-servo replay FILE.wav --home H``: the pipeline over a recording, as fast as possible."""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from service.cli.common import add_config_argument, config_from_args
from service.errors import ConfigError

if TYPE_CHECKING:
    from service.config import ServiceConfig


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "replay", help="run the pipeline over a stereo recording; one JSON line per hop"
    )
    parser.add_argument("file", type=Path, help="audio file (channel 0 = microphone 1)")
    parser.add_argument("--home", type=Path, required=True, help="home file from 'teach'")
    add_config_argument(parser)
    parser.add_argument(
        "--identify-seconds",
        type=float,
        help="each source plays alone this long at the start of the file [s]",
    )
    parser.add_argument("--out", type=Path, help="write the JSON lines here (default stdout)")
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from service.cli.cmd_run import check_home
    from service.config import ServiceConfig
    from service.home import load_home
    from service.replay import replay_config, replay_to

    home = load_home(args.home)
    if args.identify_seconds is not None and not args.identify_seconds > 0:
        raise ConfigError(f"--identify-seconds must be positive, got {args.identify_seconds}")
    if args.config:  # the home must match the configuration the user gave, before the
        base = config_from_args(args)  # file replaces its source at the home's rate
        home.check_matches(base.microphones.spacing_m, base.source.sample_rate,
                           _configured_count(base, home.n_sources), origin=str(args.home),
                           speed_of_sound=base.microphones.speed_of_sound)
    else:
        base = ServiceConfig(n_sources=home.n_sources)
    config = replay_config(base, args.file, home, args.identify_seconds)
    check_home(config, home, str(args.home))  # with from_home, its identities too
    with contextlib.ExitStack() as stack:
        try:
            out = stack.enter_context(args.out.open("w")) if args.out else sys.stdout
        except OSError as exc:
            raise ConfigError(f"{args.out}: cannot write ({exc.strerror})") from None
        summary = replay_to(config, home, out)
    if summary.hops == 0:  # else nothing at all on stdout, and a summary of zeros
        print(f"aural-servo replay: warning: {too_short(config)}", file=sys.stderr)
        return 0
    print(
        f"replayed {summary.audio_s:.1f} s of audio, {summary.hops} hops, in "
        f"{summary.wall_s:.2f} s ({summary.speed:.0f}x real time), after {summary.setup_s:.2f} s "
        "of set-up (compiled kernels loaded, FFT planned)",
        file=sys.stderr,
    )
    return 0


def too_short(config: ServiceConfig) -> str:
    """Why a replay of ``config``'s file gave no hop: it is shorter than one analysis window."""
    import soundfile as sf

    window = config.tdoa.gcc.frame_length
    rate = config.source.sample_rate
    lasts_s = sf.info(str(config.source.path)).duration
    return (
        f"{config.source.path} lasts {lasts_s:.3f} s, shorter than one analysis window "
        f"({window} samples = {window / rate:.3f} s at {rate} Hz): no hop, nothing to print"
    )


def _configured_count(config: ServiceConfig, home_count: int) -> int:
    """The configuration's number of sources; the home's when it does not say (a live source
    without ``n_sources``: the replay takes the home's)."""
    from service.sources import SimSourceConfig

    if config.n_sources is None and not isinstance(config.source, SimSourceConfig):
        return home_count
    return config.source_count()

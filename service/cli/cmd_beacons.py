"""``aural-servo beacons --config C --out DIR``: the beacon files to loop on the loudspeakers."""

from __future__ import annotations

import argparse
from pathlib import Path

from service.cli.common import (
    add_config_argument,
    add_logging_arguments,
    check_output_folder,
    config_from_args,
    positive_float,
    setup_from_args,
)


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "beacons",
        help="write source_1.wav ... source_N.wav: each loudspeaker loops its own (beacon mode)",
    )
    add_config_argument(parser, required=True)
    parser.add_argument("--out", type=Path, required=True, help="folder for the WAV files")
    parser.add_argument(
        "--seconds", type=positive_float, default=10.0,
        help="each file lasts the fewest whole code periods of at least this [s] (default 10)",
    )
    add_logging_arguments(parser)
    parser.set_defaults(handler=handle, log_level="warning", plain_logs=True)


def handle(args: argparse.Namespace) -> int:
    from service.beacons.files import write_beacon_files

    setup_from_args(args)
    config = config_from_args(args)
    check_output_folder(args.out, "--out")
    paths = write_beacon_files(config, args.out, args.seconds)
    beacons = config.beacons
    period_ms = beacons.period_samples / config.source.sample_rate * 1e3
    print(f"wrote {len(paths)} beacon files to {args.out} ({beacons.family.value} codes, period "
          f"{beacons.period_samples} samples = {period_ms:g} ms, {beacons.band_hz[0]:g}-"
          f"{beacons.band_hz[1]:g} Hz, {beacons.level_dbfs:g} dBFS RMS): loop source_k.wav on "
          "loudspeaker k")
    if not beacons.enabled:
        print("note: [beacons] enabled = false in this configuration: the service will not "
              "listen for them until it is true")
    return 0

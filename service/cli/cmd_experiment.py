"""``aural-servo experiment fig3 | fig4 | fig5 | rooms | distance``: the paper's experiments and
beyond, on the lockstep acoustic closed loop; PNG, CSV and a markdown summary into ``--out``."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from service.cli.common import check_output_folder
from service.lab import lab_refusal

NAMES = ("fig3", "fig4", "fig5", "rooms", "distance")  # = service.experiments.EXPERIMENTS
# = service.control.interaction.InteractionStrategy values; literal: --help loads no numpy
STRATEGIES = ("current", "desired-distance", "desired", "mean")


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "experiment",
        help="reproduce Fig. 3 / 4 / 5, harder rooms, online distance estimation (simulation)",
    )
    parser.add_argument("name", choices=NAMES, help="which experiment")
    parser.add_argument("--out", type=Path, required=True, help="output folder (created)")
    parser.add_argument(
        "--workers", type=int, default=1,
        help=f"processes for campaigns (spawned; this machine has {os.cpu_count()} cores)",
    )
    parser.add_argument("--quick", action="store_true", help="reduced runs (a few per condition)")
    parser.add_argument("--seed", type=int, default=0, help="base seed of every run (default 0)")
    parser.add_argument(
        "--starts", type=int, default=None,
        help="start poses per condition of a campaign (default: 99 for fig4 and rooms, "
        "30 for distance; 2-3 with --quick)",
    )
    parser.add_argument(
        "--sample-rate", type=int, default=None,
        help="microphone sample rate [Hz] (default 48000; 16000 biases tau ~5x more in reverb)",
    )
    parser.add_argument(
        "--strategy", choices=STRATEGIES, default="current",
        help="interaction matrix of fig3, fig4 and rooms (default current: the paper's "
        "L(s, ell) with the true ell; desired-distance is the daemon's L(s, ell*)); fig5 and "
        "distance compare strategies themselves",
    )
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    if (refusal := lab_refusal(f"experiment {args.name}")) is not None:
        print(refusal, file=sys.stderr)
        return 1
    from service.control.interaction import InteractionStrategy
    from service.experiments import EXPERIMENTS, ExperimentOptions
    from service.experiments.options import DEFAULT_SAMPLE_RATE

    check_output_folder(args.out, "--out")  # the files are written after the runs
    options = ExperimentOptions(
        out=args.out, workers=args.workers, quick=args.quick, seed=args.seed, starts=args.starts,
        sample_rate=DEFAULT_SAMPLE_RATE if args.sample_rate is None else args.sample_rate,
        strategy=InteractionStrategy(args.strategy),
    )
    result = EXPERIMENTS[args.name](options)
    print(result.markdown)
    for path in result.files:
        print(f"wrote {path}")
    print(f"experiment {args.name}: wall time {result.wall_s:.1f} s with {args.workers} worker(s)")
    return 0

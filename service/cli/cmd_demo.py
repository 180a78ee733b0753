"""``aural-servo demo``: the embedded default (simulated room + base + Zenoh on loopback)."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from service.cli.common import add_logging_arguments, check_output_folder, setup_from_args
from service.errors import ConfigError
from service.kinematics import DriveModel

SUCCESS_POSITION_M = 0.05
SUCCESS_HEADING_DEG = 2.0


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "demo",
        help="home a simulated base in a simulated room through Zenoh on 127.0.0.1 (Fig. 3)",
    )
    parser.add_argument(
        "--gamma",
        type=float,
        default=None,
        help="wall energy absorption, the paper's reverberation (1 = anechoic; default 0.9)",
    )
    parser.add_argument(
        "--rt60", type=float, default=None,
        help="reverberation time [s] instead of --gamma (0.075-0.3 calibrated in this room)",
    )
    parser.add_argument(
        "--beacons", action="store_true",
        help="beacon mode: the sources loop their codes, the service matched-filters them",
    )
    parser.add_argument(
        "--model",
        choices=[m.value for m in DriveModel],
        default=DriveModel.HOLONOMIC.value,
        help="holonomic: the paper's task; unicycle: a home 0.8 m straight ahead",
    )
    parser.add_argument("--max-time", type=float, default=60.0, help="give up after [s]")
    parser.add_argument(
        "--out", type=Path, default=Path("aural-servo-demo"), help="folder of the trajectory PNG"
    )
    parser.add_argument("--json", action="store_true", help="print a JSON summary at the end")
    parser.add_argument(
        "--dashboard",
        nargs="?",
        const="127.0.0.1:8080",
        metavar="HOST:PORT",
        help="serve the live dashboard beside the demo (default 127.0.0.1:8080) and print its URL",
    )
    add_logging_arguments(parser)
    parser.set_defaults(handler=handle, log_level="warning")


def handle(args: argparse.Namespace) -> int:
    from service.demo import DemoSettings, run_demo
    setup_from_args(args)
    if args.gamma is not None and args.rt60 is not None:
        raise ConfigError("--gamma and --rt60 both set the room's reverberation: give one")
    if args.gamma is None:
        args.gamma = 0.9
    if not 0 < args.gamma <= 1:
        raise ConfigError(f"--gamma must be in (0, 1], got {args.gamma}")
    if args.rt60 is not None and not 0 < args.rt60 <= 3:
        raise ConfigError(f"--rt60 must be in (0, 3] s, got {args.rt60}")
    if not args.max_time > 0:
        raise ConfigError(f"--max-time must be positive, got {args.max_time}")
    check_output_folder(args.out, "--out")  # the plot is written after the whole run
    settings = DemoSettings(
        absorption=args.gamma,
        rt60_s=args.rt60,
        beacons=args.beacons,
        model=DriveModel(args.model),
        max_time_s=args.max_time,
        out_dir=args.out,
    )
    progress = (lambda line: None) if args.json else print
    if args.dashboard is None:
        result = run_demo(settings, progress=progress)
    else:
        from service.dashboard.app import parse_http
        from service.dashboard.child import READY_PREFIX, dashboard_process
        from service.demo import free_port

        parse_http(args.dashboard)  # a typo is one line before anything starts
        settings = dataclasses.replace(settings, router_port=free_port())
        connect = f"tcp/127.0.0.1:{settings.router_port}"
        with dashboard_process(args.dashboard, connect) as dashboard:
            print(f"{READY_PREFIX}{dashboard.url}", flush=True)
            result = run_demo(settings, progress=progress)
    ok = (
        result.converged
        and result.final_position_error_m <= SUCCESS_POSITION_M
        and result.final_heading_error_deg <= SUCCESS_HEADING_DEG
    )
    if args.json:
        print(json.dumps(result.summary()))
    else:
        verdict = "home reached" if ok else "home NOT reached"
        plot = f"; trajectory plot: {result.plot}" if result.plot is not None else ""
        print(
            f"{verdict}: final error {result.final_position_error_m * 100:.1f} cm, "
            f"{result.final_heading_error_deg:.2f} deg after {result.duration_s:.1f} s{plot}"
        )
        if result.safety is not None:
            print(f"safety: {result.safety.outcome()}")
    return 0 if ok else 1

"""``aural-servo simulate --ideal``: the ideal homing loop (geometry only, no acoustics)."""

from __future__ import annotations

import argparse
import json

from service.control.config import ControlConfig
from service.control.interaction import InteractionStrategy
from service.errors import ConfigError
from service.kinematics import DriveModel
from service.simulation.ideal import IdealLoopSettings, run_ideal_homing

# the daemon's defaults ([control] of the configuration), so that both run the same law
DEFAULT_STRATEGY: InteractionStrategy = ControlConfig.model_fields["strategy"].default
DEFAULT_GAIN: float = ControlConfig.model_fields["gain"].default


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "simulate", help="run the homing task of Fig. 3 in simulation and print a summary"
    )
    parser.add_argument(
        "--ideal",
        action="store_true",
        help="ideal features from geometry (no acoustics); the only mode of this command",
    )
    parser.add_argument(
        "--strategy",
        choices=[s.value for s in InteractionStrategy],
        default=DEFAULT_STRATEGY.value,
        help="interaction-matrix approximation (default: %(default)s, as the daemon's "
        "control.strategy; current uses the true distances)",
    )
    parser.add_argument(
        "--gain", type=float, default=DEFAULT_GAIN, help="lambda [1/s] (default: %(default)s)"
    )
    parser.add_argument(
        "--model", choices=[m.value for m in DriveModel], default=DriveModel.HOLONOMIC.value
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    if not args.ideal:
        raise ConfigError(
            "only --ideal is available here; the acoustic closed loop is 'aural-servo demo'"
        )
    if not args.gain > 0:
        raise ConfigError(f"--gain must be positive, got {args.gain}")
    control = ControlConfig(strategy=InteractionStrategy(args.strategy), gain=args.gain)
    run = run_ideal_homing(control, settings=IdealLoopSettings(base_model=DriveModel(args.model)))
    summary = run.summary()
    if args.json:
        print(json.dumps(summary))
    else:
        verdict = "converged" if run.converged else "did NOT converge"
        print(
            f"ideal homing ({args.strategy}, {args.model}): {verdict} after {run.steps} steps "
            f"({summary['sim_time_s']:.2f} s simulated); final error "
            f"{run.final_position_error_m * 1000:.2f} mm, {run.final_heading_error_deg:.3f} deg"
        )
    return 0 if run.converged else 1

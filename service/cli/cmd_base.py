"""``aural-servo base --sim [--model holonomic|unicycle]``: run the simulated kinematic base on
the bus until SIGINT/SIGTERM (or ``--duration``), printing its pose once per ``--print-every``."""

from __future__ import annotations

import argparse
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from pydantic import ValidationError

from adapters.config import GovernorConfig, LimitsConfig, RunnerConfig, SimBaseConfig
from adapters.runner import AdapterRunner
from adapters.sim_base import SimBase
from service.bus.cli_args import add_bus_arguments, bus_config_from_args
from service.bus.config import BusConfig
from service.bus.keys import key_layout
from service.bus.session import open_session, resolved_endpoints
from service.cli.common import (
    DefaultsHelpFormatter,
    bounded_by_duration,
    positive_float,
    signals_set,
)
from service.errors import ConfigError
from service.messages import Pose2D
from service.scene import DEFAULT_SCENE


@dataclass(frozen=True)
class BaseRun:
    """Everything ``main`` needs: bus, runner and base configs, start pose, output cadence."""

    bus: BusConfig
    runner: RunnerConfig
    sim: SimBaseConfig
    start: Pose2D | None  # base pose [m, m, rad]; None: the scene's mic-frame start pose
    print_every_s: float  # 0: silent
    duration_s: float | None  # None: until a signal


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "base",
        help="run a base adapter on the bus (--sim: simulated base)",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--sim", action="store_true", help="the simulated kinematic base (required)")
    p.add_argument(
        "--model", choices=["holonomic", "unicycle"], default="holonomic", help="drive kinematics"
    )
    p.add_argument("--name", default="sim_base", help="adapter name (liveliness key)")
    p.add_argument("--rate", type=float, default=50.0, help="apply/publish rate [Hz]")
    p.add_argument("--timeout", type=float, default=0.5, help="command timeout [s]")
    p.add_argument("--max-linear", type=float, default=0.5, help="|vx|, |vy| limit [m/s]")
    p.add_argument("--max-angular", type=float, default=1.5, help="|wz| limit [rad/s]")
    p.add_argument("--max-accel", type=float, default=1.0, help="linear accel limit [m/s^2]")
    p.add_argument("--max-angular-accel", type=float, default=3.0, help="[rad/s^2]")
    p.add_argument(
        "--start",
        nargs=3,
        type=float,
        metavar=("X", "Y", "THETA_DEG"),
        help="start pose of the base [m, m, deg]; default: scene start of the mics",
    )
    p.add_argument(
        "--print-every", type=float, default=1.0, help="print the pose this often [s], 0: never"
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        help="stop after this long [s], the wait for a router included",
    )
    add_bus_arguments(p)
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    if not args.sim:
        raise ConfigError("only the simulated base exists: use --sim")
    try:
        limits = LimitsConfig(
            max_linear_x=args.max_linear,
            max_linear_y=args.max_linear,
            max_angular_z=args.max_angular,
            max_accel_linear_x=args.max_accel,
            max_accel_linear_y=args.max_accel,
            max_accel_angular_z=args.max_angular_accel,
        )
        governor = GovernorConfig(command_timeout_s=args.timeout, limits=limits)
        sim = SimBaseConfig(model=args.model, governor=governor)
        runner = RunnerConfig(name=args.name, rate_hz=args.rate)
    except ValidationError as exc:
        raise ConfigError(f"invalid base option: {exc.errors()[0]['msg']}") from exc
    start = None
    if args.start:
        start = Pose2D(args.start[0], args.start[1], math.radians(args.start[2]))
    run = BaseRun(bus_config_from_args(args), runner, sim, start, args.print_every, args.duration)
    return main(run)


def _printer(every: float) -> Callable[[AdapterRunner], None]:
    next_time = [time.monotonic()]

    def on_tick(runner: AdapterRunner) -> None:
        now = time.monotonic()
        if every <= 0 or now < next_time[0]:
            return
        next_time[0] = now + every
        base, counts = runner.adapter, runner.subscriber.counts()
        p, t = base.pose, base.twist
        print(
            f"pose x={p.x:+.3f} y={p.y:+.3f} theta={math.degrees(p.theta):+.1f}deg | "
            f"twist vx={t.linear_x:+.3f} vy={t.linear_y:+.3f} wz={t.angular_z:+.3f} | "
            f"{base.governor.reason.value} | received={counts.received} "
            f"malformed={counts.malformed} non_finite={counts.non_finite}",
            flush=True,
        )

    return on_tick


def main(run: BaseRun) -> int:
    """Run the simulated base in real time until a signal or ``duration_s`` [s] (from the
    start: the wait for a router is part of it)."""
    now = time.monotonic()
    bus = bounded_by_duration(run.bus, run.duration_s)
    if run.start is None:
        base = SimBase.at_mic_pose(DEFAULT_SCENE.start.to_pose(), run.sim, start_time=now)
    else:
        base = SimBase(run.sim, start=run.start, start_time=now)
    keys = key_layout(bus)
    stop = threading.Event()
    mode, listen, connect = resolved_endpoints(bus)
    print(
        f"sim base ({run.sim.model.value}): {mode.value}, listen {list(listen)}, "
        f"connect {list(connect)}",
        flush=True,
    )
    with (
        open_session(bus) as session,  # Ctrl-C while waiting for the router: exit 130
        signals_set(stop),
        AdapterRunner(session, bus, base, run.runner) as runner,
    ):
        print(
            f"sim base up: {keys.cmd_vel} -> {keys.odom}, {keys.pose}, {keys.base_state}; "
            f"alive {keys.adapter_alive(run.runner.name)}",
            flush=True,
        )
        left_s = None if run.duration_s is None else now + run.duration_s - time.monotonic()
        timer = threading.Timer(max(left_s or 0.0, 0.0), stop.set)
        if left_s is not None:
            timer.start()
        try:
            runner.run(stop, _printer(run.print_every_s))
        finally:
            timer.cancel()
    return 0

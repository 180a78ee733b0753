"""``aural-servo router [--listen tcp/127.0.0.1:7447]``: a Zenoh router from the package, for
robots without zenohd; runs until SIGINT/SIGTERM (or ``--duration``)."""

from __future__ import annotations

import argparse
import threading
from pathlib import Path

from pydantic import ValidationError

from service.bus.config import BusConfig, SessionMode
from service.bus.session import open_session, resolved_endpoints
from service.cli.common import positive_float, signals_set
from service.errors import ConfigError


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("router", help="run a Zenoh router (default tcp/127.0.0.1:7447)")
    p.add_argument(
        "-l",
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="listen endpoint, repeatable (default tcp/127.0.0.1:7447)",
    )
    p.add_argument(
        "-e",
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="another router to connect to, repeatable",
    )
    p.add_argument(
        "-c",
        "--zenoh-config",
        type=Path,
        metavar="FILE",
        help="Zenoh JSON5 configuration file (flags override it)",
    )
    p.add_argument("--duration", type=positive_float, help="stop after this long [s]")
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    try:
        config = BusConfig(
            mode=SessionMode.ROUTER,
            listen=tuple(args.listen) if args.listen else None,
            connect=tuple(args.connect) if args.connect else None,
            zenoh_config_file=args.zenoh_config,
        )
    except ValidationError as exc:
        raise ConfigError(f"invalid router option: {exc.errors()[0]['msg']}") from exc
    return main(config, args.duration)


def main(config: BusConfig, duration_s: float | None = None) -> int:
    """Hold a router session open until a signal or ``duration_s`` [s]."""
    stop = threading.Event()
    _, listen, connect = resolved_endpoints(config)
    with signals_set(stop), open_session(config) as session:
        print(
            f"router {session.zid()} listening on {list(listen)}, connected to {list(connect)}",
            flush=True,
        )
        stop.wait(duration_s)
    return 0

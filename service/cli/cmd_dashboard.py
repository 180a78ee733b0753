"""``aural-servo dashboard [--http HOST:PORT] [bus options]``: a live view in the browser of what
the service hears, believes and does (read only)."""

from __future__ import annotations

import argparse
import signal
import threading

from service.bus.cli_args import add_bus_arguments, bus_config_from_args

DEFAULT_HTTP = "127.0.0.1:8080"


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "dashboard", help="serve a live, read-only view of the service in the browser"
    )
    p.add_argument(
        "--http",
        default=DEFAULT_HTTP,
        metavar="HOST:PORT",
        help=f"where to serve the page (default {DEFAULT_HTTP}, this machine only; port 0: "
        "a free one)",
    )
    add_bus_arguments(p)
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    from service.dashboard.app import DashboardConfig, parse_http, run_dashboard
    from service.dashboard.child import READY_PREFIX

    host, port = parse_http(args.http)
    config = DashboardConfig(host=host, port=port, bus=bus_config_from_args(args))
    # SIGTERM as Ctrl-C: it also ends the wait for a router that is not up yet
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    run_dashboard(config, threading.Event(), lambda url: print(f"{READY_PREFIX}{url}", flush=True))
    return 0

"""Helpers shared by the daemon's commands (not a command module: no ``cmd_`` prefix)."""

from __future__ import annotations

import argparse
import signal
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from service.logs import setup_logging

if TYPE_CHECKING:
    from service.config import ServiceConfig


def add_config_argument(parser: argparse.ArgumentParser, required: bool = False) -> None:
    parser.add_argument(
        "--config",
        type=Path,
        required=required,
        help="TOML configuration (see deploy/config/); AURAL_SERVO__SECTION__KEY overrides",
    )


def add_logging_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--log-level", default="info", choices=["debug", "info", "warning", "error"]
    )
    parser.add_argument(
        "--plain-logs", action="store_true", help="human-readable logs instead of JSON lines"
    )


def setup_from_args(args: argparse.Namespace) -> None:
    setup_logging(args.log_level, structured=not args.plain_logs)


def config_from_args(args: argparse.Namespace) -> ServiceConfig:
    from service.config import load_config

    return load_config(args.config)


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM (the daemon then publishes a zero twist and exits)."""
    stop = threading.Event()

    def handler(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop

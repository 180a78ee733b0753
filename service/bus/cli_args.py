"""Command-line options shared by every command that opens the bus (zenoh common.py style:
an optional Zenoh JSON5 file first, then these flags)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pydantic import ValidationError

from service.bus.config import BusConfig, RosTransport, SessionMode, StampSource, TwistType
from service.bus.config import TypeHashStyle as HashStyle
from service.errors import ConfigError


def add_bus_arguments(parser: argparse.ArgumentParser, *, mode: bool = True) -> None:
    """Add the Zenoh/bus options to ``parser``."""
    group = parser.add_argument_group("bus (Zenoh; default: client of tcp/127.0.0.1:7447)")
    if mode:
        group.add_argument("--mode", choices=[m.value for m in SessionMode], help="session mode")
    group.add_argument(
        "-l",
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="listen endpoint, repeatable (e.g. tcp/127.0.0.1:7447)",
    )
    group.add_argument(
        "-e",
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="connect endpoint, repeatable (e.g. tcp/127.0.0.1:7447)",
    )
    group.add_argument(
        "-c",
        "--zenoh-config",
        type=Path,
        metavar="FILE",
        help="Zenoh JSON5 configuration file (flags override it)",
    )
    group.add_argument(
        "--connect-timeout", type=float, help="wait at most this long for the router [s]"
    )
    group.add_argument("--namespace", default="robot", help="key prefix (default: robot)")
    group.add_argument("--twist-type", choices=[t.value for t in TwistType], default="twist")
    group.add_argument(
        "--ros-transport",
        choices=[t.value for t in RosTransport],
        default="bridge",
        help="bridge: <ns>/cmd_vel; rmw_zenoh: rmw_zenoh keys",
    )
    group.add_argument("--domain-id", type=int, default=0, help="ROS_DOMAIN_ID (rmw_zenoh)")
    group.add_argument(
        "--type-hash",
        choices=[h.value for h in HashStyle],
        default="rihs01",
        help="rmw_zenoh type-hash chunk (not_supported on Humble)",
    )
    group.add_argument(
        "--stamp",
        choices=[s.value for s in StampSource],
        default="wall_clock",
        help="header.stamp of stamped messages",
    )


def bus_config_from_args(args: argparse.Namespace, **overrides: object) -> BusConfig:
    """The BusConfig of parsed ``args``; ``overrides`` win (e.g. mode=SessionMode.ROUTER)."""
    values: dict[str, object] = {
        "mode": getattr(args, "mode", None),
        "listen": tuple(args.listen) if args.listen else None,
        "connect": tuple(args.connect) if args.connect else None,
        "zenoh_config_file": args.zenoh_config,
        "connect_timeout_s": args.connect_timeout,
        "namespace": args.namespace,
        "twist_type": args.twist_type,
        "ros_transport": args.ros_transport,
        "ros_domain_id": args.domain_id,
        "type_hash": args.type_hash,
        "stamp_source": args.stamp,
    }
    values.update(overrides)
    try:
        return BusConfig.model_validate(values)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ConfigError(f"invalid bus option {where}: {first['msg']}") from exc

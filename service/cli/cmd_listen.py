"""``aural-servo listen [--key KEY ...] [--all]``: print our keys' samples, decoded (twists,
odometry, poses, status JSON), and liveliness changes, one line each. By default the latest
sample of each key, at most ``MAX_LINES_PER_S`` lines a second (the daemon publishes ~30 twists
and statuses a second, a base 50 poses); ``--all`` prints every sample."""

from __future__ import annotations

import argparse
import json
import math
import queue
import sys
import threading
import time

import zenoh

from service.bus import codec
from service.bus.cli_args import add_bus_arguments, bus_config_from_args
from service.bus.config import BusConfig, RosTransport, TwistType
from service.bus.keys import key_layout
from service.bus.session import open_session
from service.cli.common import bounded_by_duration, positive_float, positive_int, signals_set
from service.errors import BusError, ConfigError
from service.messages import Pose2D, Twist2D

MAX_LINES_PER_S = 10.0  # data lines printed without --all [1/s]


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser("listen", help="print decoded twists, poses and status from the bus")
    p.add_argument(
        "--key",
        action="append",
        metavar="KEYEXPR",
        help="key expression to watch, repeatable (default: <namespace>/**)",
    )
    p.add_argument(
        "--all",
        action="store_true",
        help="print every sample (default: the latest of each key, at most "
        f"{MAX_LINES_PER_S:g} lines/s)",
    )
    p.add_argument("--count", type=positive_int, help="exit after printing this many data lines")
    p.add_argument(
        "--duration",
        type=positive_float,
        help="exit after this long [s], the wait for a router included",
    )
    add_bus_arguments(p)
    p.set_defaults(handler=_handle)


def _handle(args: argparse.Namespace) -> int:
    return main(bus_config_from_args(args), args.key, args.count, args.duration, args.all)


def checked_keys(keys: list[str]) -> list[str]:
    """``keys`` if each is a valid Zenoh key expression, else a ConfigError naming the bad one
    (checked before the session opens: zenoh's own error is a traceback from the subscriber)."""
    for key in keys:
        try:
            zenoh.KeyExpr(key)
        except zenoh.ZError as exc:
            # zenoh repeats the key and appends " at <its Rust source file>:<line>": both go
            reason = str(exc).removeprefix(f"Invalid Key Expr `{key}`: ").rsplit(" at /", 1)[0]
            raise ConfigError(f"--key {key!r} is not a valid key expression: {reason}") from None
    return keys


def _twist_line(twist: Twist2D) -> str:
    return f"vx={twist.linear_x:+.4f} vy={twist.linear_y:+.4f} wz={twist.angular_z:+.4f}"


def _pose_line(pose: Pose2D) -> str:
    return f"x={pose.x:+.4f} y={pose.y:+.4f} theta={math.degrees(pose.theta):+.2f}deg"


def describe(key: str, payload: bytes) -> str:
    """One human line for a sample; the type comes from the key (ours or rmw_zenoh's)."""
    chunks = key.split("/")
    try:
        if "geometry_msgs::msg::dds_::Twist_" in chunks or (
            chunks[-1] == "cmd_vel" and len(payload) == codec.TWIST_CDR_SIZE
        ):
            return "Twist " + _twist_line(codec.decode_twist(payload))
        if "geometry_msgs::msg::dds_::TwistStamped_" in chunks or chunks[-1] == "cmd_vel":
            twist = codec.decode_twist(payload, TwistType.TWIST_STAMPED)
            return f"TwistStamped {_twist_line(twist)} stamp={codec.decode_twist_stamp_ns(payload)}"
        if "nav_msgs::msg::dds_::Odometry_" in chunks or chunks[-1] == "odom":
            pose, twist, _ = codec.decode_odometry(payload)
            return f"Odometry {_pose_line(pose)} {_twist_line(twist)}"
        if "geometry_msgs::msg::dds_::PoseStamped_" in chunks or chunks[-1] == "pose":
            pose, _ = codec.decode_pose_stamped(payload)
            return f"PoseStamped {_pose_line(pose)}"
    except BusError as exc:
        return f"malformed ({exc})"
    try:
        return json.dumps(json.loads(payload), separators=(",", ":"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        return f"{len(payload)} bytes {payload[:32].hex()}"


def _attachment_note(sample: zenoh.Sample) -> str:
    if sample.attachment is None:
        return ""
    raw = sample.attachment.to_bytes()
    try:
        att = codec.RmwAttachment.decode(raw)
    except BusError:
        return f" [attachment {len(raw)} bytes]"
    return f" [rmw seq={att.sequence_number} ts={att.source_timestamp_ns}]"


def default_keys(config: BusConfig) -> list[str]:
    """Key expressions watched without --key: the namespace, and rmw_zenoh's keys in that mode."""
    layout = key_layout(config)
    keys = [layout.all_keys()]
    if config.ros_transport is RosTransport.RMW_ZENOH:
        rmw = "/".join(c for c in (str(config.ros_domain_id), layout.namespace, "**") if c)
        if not zenoh.KeyExpr(keys[0]).includes(zenoh.KeyExpr(rmw)):  # namespace '': '**'
            keys.append(rmw)
    return keys


def main(
    config: BusConfig,
    keys: list[str] | None = None,
    count: int | None = None,
    duration_s: float | None = None,
    every_sample: bool = False,
) -> int:
    """Print samples until a signal, ``count`` data lines or ``duration_s`` [s] (the wait for
    a router included). Without ``every_sample``, each key's latest sample waits for its turn,
    one line per 1 / MAX_LINES_PER_S [s], the key pending longest first; liveliness changes are
    printed when they happen."""
    keys = checked_keys(keys) if keys else default_keys(config)
    deadline = None if duration_s is None else time.monotonic() + duration_s
    config = bounded_by_duration(config, duration_s)
    lines: queue.Queue[tuple[str | None, str]] = queue.Queue()  # (key, or None: liveliness)

    def on_data(sample: zenoh.Sample) -> None:
        body = describe(str(sample.key_expr), sample.payload.to_bytes())
        key = str(sample.key_expr)
        lines.put((key, f"{key}: {body}{_attachment_note(sample)}"))

    def on_alive(sample: zenoh.Sample) -> None:
        lines.put((None, f"alive {str(sample.kind).rsplit('.', 1)[-1]} {sample.key_expr}"))

    stop = threading.Event()
    pending: dict[str, str] = {}  # key -> its latest line; a key keeps its place when updated
    period_s = 0.0 if every_sample else 1.0 / MAX_LINES_PER_S
    next_line_at = 0.0
    printed = 0
    with open_session(config) as session, signals_set(stop):
        subs = [session.declare_subscriber(k, on_data) for k in keys]
        alive = key_layout(config).alive_prefix + "/**"
        subs.append(session.liveliness().declare_subscriber(alive, on_alive, history=True))
        shown = "every sample" if every_sample else (
            f"latest sample of each key, at most {MAX_LINES_PER_S:g} lines/s; --all for every one"
        )
        print(f"listening to {', '.join(keys)} and {alive} ({shown})", file=sys.stderr, flush=True)
        while not stop.is_set() and (count is None or printed < count):
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                break
            if pending and now >= next_line_at:
                print(pending.pop(next(iter(pending))), flush=True)
                printed += 1
                next_line_at = now + period_s
                continue
            wait = next_line_at - now if pending else 0.1
            if deadline is not None:
                wait = min(wait, deadline - now)
            try:
                key, line = lines.get(timeout=max(wait, 0.0))
            except queue.Empty:
                continue
            if key is None:
                print(line, flush=True)
            else:
                pending[key] = line
        for sub in subs:
            sub.undeclare()
    return 0

"""``aural-servo analyze``: what a source layout lets the robot control at one pose (Sec. III)."""

from __future__ import annotations

import argparse
import json
import math

from service.errors import ConfigError
from service.messages import Pose2D


def parse_sources(text: str) -> list[tuple[float, float]]:
    """'x1,y1;x2,y2' -> [(x1, y1), (x2, y2)] [m]."""
    points = []
    for chunk in text.split(";"):
        parts = [p.strip() for p in chunk.split(",")]
        if len(parts) != 2:
            raise ConfigError(f"--sources expects 'x1,y1;x2,y2;...', got {chunk!r}")
        points.append((_number(parts[0], "--sources"), _number(parts[1], "--sources")))
    return points


def parse_pose(text: str) -> Pose2D:
    """'x,y,theta_deg' -> Pose2D (theta in rad)."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 3:
        raise ConfigError(f"--pose expects 'x,y,theta_deg', got {text!r}")
    x, y, theta = (_number(p, "--pose") for p in parts)
    return Pose2D(x, y, math.radians(theta))


def _number(text: str, option: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"{option}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ConfigError(f"{option}: {text!r} is not finite")
    return value


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "analyze", help="rank, determinant and singular circle of a source layout at a pose"
    )
    parser.add_argument("--sources", required=True, help="'x1,y1;x2,y2;x3,y3' in metres")
    parser.add_argument("--pose", required=True, help="mic-frame pose 'x,y,theta_deg'")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from service.control.analysis import analyze_pose  # scipy: not for every command's start

    result = analyze_pose(parse_sources(args.sources), parse_pose(args.pose))
    report = {
        "n_sources": result.n_sources,
        "rank": result.rank,
        "virtual_link_class": result.link_class,
        "determinant": result.determinant,
        "condition_number": result.condition_number,
        "singular_values": list(result.singular_values),
        "singular_circle_distance_m": result.singular_circle_distance_m,
        "singular": result.singular,
        "kernel": result.kernel.T.tolist(),
        "verdict": result.verdict(),
    }
    if args.json:
        print(json.dumps(report))
        return 0
    for key, value in report.items():
        print(f"{key}: {value}")
    return 0

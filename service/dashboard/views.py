"""What the page is sent: each bus message reduced to the fields it draws, checked on the way.

Pure functions of the payload bytes; each raises BusError when the message is not what it
claims (then the feed counts it as malformed). Units on the page: tau in microseconds, times
in seconds, twists in m/s and rad/s, poses in metres and radians (world frame).
"""

from __future__ import annotations

import math
from typing import Any

from service.bus import codec
from service.errors import BusError

US = 1e6  # seconds -> microseconds
MAX_ITEMS = 16  # sources or channels in a list: the configuration allows n_sources <= 16


def _number(value: Any, what: str, scale: float = 1.0) -> float | None:
    """A finite float (times ``scale``), None for JSON null; BusError for anything else."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise BusError(f"{what} is not a number: {value!r}")
    value = float(value) * scale
    return value if math.isfinite(value) else None


def _list(values: Any, what: str) -> list[Any]:
    """A list of at most MAX_ITEMS (a page draws a chart, a bar, a dot for each); BusError
    for anything else."""
    if not isinstance(values, list):
        raise BusError(f"{what} is not a list: {values!r}")
    if len(values) > MAX_ITEMS:
        raise BusError(f"{what} has {len(values)} items (at most {MAX_ITEMS})")
    return values


def _numbers(values: Any, what: str, scale: float = 1.0) -> list[float | None]:
    return [_number(v, what, scale) for v in _list(values, what)]


def _text(value: Any, what: str) -> str:
    if value is None:
        return ""
    if not isinstance(value, str):
        raise BusError(f"{what} is not a string: {value!r}")
    return value


def _object(doc: Any, what: str) -> dict[str, Any]:
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise BusError(f"{what} is not an object: {doc!r}")
    return doc


def _pose(doc: Any, what: str) -> dict[str, float] | None:
    if doc is None:
        return None
    pose = codec.pose_from_dict(_object(doc, what))
    if not pose.is_finite():
        raise BusError(f"{what} is not finite: {doc!r}")
    return {"x": pose.x, "y": pose.y, "theta": pose.theta}


def status_view(payload: bytes) -> dict[str, Any]:
    """The page's view of a service status (``<ns>/status``)."""
    doc = codec.decode_status(payload)
    state = _text(doc.get("state"), "state")
    if not state:
        raise BusError("a status without a state")
    sources = []
    for i, src in enumerate(_list(doc.get("sources") or [], "sources")):
        src = _object(src, f"sources[{i}]")
        sources.append({
            "tau_us": _number(src.get("tau_s"), "tau_s", US),
            "std_us": _number(src.get("std_s"), "std_s", US),
            "confidence": _number(src.get("confidence"), "confidence"),
            "state": _text(src.get("state"), "source state"),
        })
    twist = _object(doc.get("twist"), "twist")
    latency = _object(doc.get("latency_ms"), "latency_ms")
    level = _object(doc.get("input"), "input")
    runner = _object(doc.get("runner"), "runner")
    stats = _object(doc.get("source_stats"), "source_stats")
    scene = _object(doc.get("scene"), "scene")
    hop = [_number(latency.get(k), f"latency_ms.{k}") for k in ("tracker", "servo")]
    identifying = doc.get("identifying_source")
    if identifying is not None and (isinstance(identifying, bool)
                                    or not isinstance(identifying, int)):
        raise BusError(f"identifying_source is not an index: {identifying!r}")
    counters = {k: _number(runner.get(k), k) for k in ("blocks_dropped", "device_losses")}
    counters.update({k: _number(stats.get(k), k) for k in ("overflows", "dropped_frames")})
    return {
        "time_s": _number(doc.get("time_s"), "time_s"),
        "state": state,
        "reason": _text(doc.get("reason"), "reason"),
        "detail": _text(doc.get("detail"), "detail"),
        "identifying": identifying,
        "sources": sources,
        "tau_star_us": _numbers(doc.get("tau_star_s", []), "tau_star_s", US),
        "error_norm_us": _number(doc.get("error_norm_s"), "error_norm_s", US),
        "condition_number": _number(doc.get("condition_number"), "condition_number"),
        "rank": _number(doc.get("rank"), "rank"),
        "twist": {k: _number(twist.get(k), f"twist.{k}")
                  for k in ("linear_x", "linear_y", "angular_z")},
        "hop_ms": None if hop[0] is None or hop[1] is None else hop[0] + hop[1],
        "rms_dbfs": _numbers(level.get("rms_dbfs", []), "rms_dbfs"),
        "peak_dbfs": _numbers(level.get("peak_dbfs", []), "peak_dbfs"),
        "counters": counters,
        "scene": {
            "room_size_m": _numbers(scene.get("room_size_m", []), "room_size_m"),
            "sources": [_numbers(p, "scene.sources")
                        for p in _list(scene.get("sources", []), "scene.sources")],
            "home": _pose(scene.get("home"), "scene.home"),
        } if scene else None,
    }


def base_view(payload: bytes) -> dict[str, Any]:
    """The page's view of a base adapter's state (``<ns>/base/state``): the microphone
    frame's pose in the world (what the home is a pose of; the top view draws it)."""
    doc = codec.decode_base_state(payload)
    mic = _pose(doc.get("mic_pose"), "mic_pose")
    if mic is None:
        raise BusError("a base state without mic_pose")
    return {"mic_pose": mic}


def twist_check(payload: bytes, twist_type: Any) -> None:
    """BusError unless ``payload`` is a finite twist of ``twist_type`` (only counted)."""
    if not codec.decode_twist(payload, twist_type).is_finite():
        raise BusError("a non-finite twist")

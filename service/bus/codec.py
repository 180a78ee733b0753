"""Every wire format of aural-servo, in one module.

* Twists, odometry and poses: ROS 2 CDR (little-endian, 4-byte encapsulation header
  ``00 01 00 00``) serialised by rosbags with the Jazzy type store (twists, sent every hop,
  are packed with ``struct`` into the same bytes); what zenoh-bridge-ros2dds forwards to DDS
  and what rmw_zenoh_cpp carries. A geometry_msgs/msg/Twist is 52 bytes.
* The rmw_zenoh attachment: 33 bytes, int64 LE sequence number (from 1) | int64 LE source
  timestamp [ns since the UNIX epoch] | 0x10 | 16-byte GID (rmw_zenoh_cpp 0.1.2+ Humble,
  0.2.4+ Jazzy, 0.6.0+ Kilted/Rolling; older releases used a 77-byte key/value form).
* Status and base state: UTF-8 JSON objects carrying ``schema`` and ``version``.

Decoders raise :class:`BusError` on malformed bytes and never return partially decoded data;
a twist with non-finite values decodes (callers check ``is_finite``) so that it can be counted.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import json
import math
import struct
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from service.bus.config import TwistType
from service.bus.keys import ODOMETRY, POSE_STAMPED, TWIST, TWIST_STAMPED
from service.errors import BusError
from service.messages import Pose2D, Twist2D

CDR_LE_HEADER = b"\x00\x01\x00\x00"
TWIST_CDR_SIZE = 52
RMW_ATTACHMENT_SIZE = 33
GID_SIZE = 16
_MAX_CDR_PADDING = 3  # serialisers may round the buffer up to 4 bytes

STATUS_SCHEMA = "aural_servo.status"
STATUS_VERSION = 1
BASE_STATE_SCHEMA = "aural_servo.base_state"
BASE_STATE_VERSION = 1


@functools.cache
def typestore() -> Any:
    """The rosbags ROS 2 Jazzy type store (loaded once, ~0.1 s)."""
    return get_typestore(Stores.ROS2_JAZZY)


def ros_type_of(twist_type: TwistType) -> str:
    return TWIST if twist_type is TwistType.TWIST else TWIST_STAMPED


# --- time and geometry helpers ---------------------------------------------------------------


def _time_msg(stamp_ns: int) -> Any:
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return typestore().types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def _header(stamp_ns: int, frame_id: str) -> Any:
    return typestore().types["std_msgs/msg/Header"](stamp=_time_msg(stamp_ns), frame_id=frame_id)


def _vector3(x: float, y: float, z: float) -> Any:
    return typestore().types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def _twist_msg(twist: Twist2D) -> Any:
    return typestore().types[TWIST](
        linear=_vector3(twist.linear_x, twist.linear_y, 0.0),
        angular=_vector3(0.0, 0.0, twist.angular_z),
    )


def _pose_msg(pose: Pose2D) -> Any:
    types = typestore().types
    half = 0.5 * pose.theta
    return types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=pose.x, y=pose.y, z=0.0),
        orientation=types["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)
        ),
    )


def _pose_from_msg(msg: Any) -> Pose2D:
    q = msg.orientation
    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    return Pose2D(float(msg.position.x), float(msg.position.y), yaw)


def stamp_ns_of(msg_header: Any) -> int:
    """Nanoseconds of a std_msgs/Header stamp."""
    return int(msg_header.stamp.sec) * 1_000_000_000 + int(msg_header.stamp.nanosec)


# --- CDR --------------------------------------------------------------------------------------


def _serialize(msg: Any, ros_type: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, ros_type))


def _deserialize(payload: bytes, ros_type: str) -> Any:
    """Strict CDR decode: the little- or big-endian header, no more than alignment padding."""
    if len(payload) < 4 or payload[:4] not in (CDR_LE_HEADER, b"\x00\x00\x00\x00"):
        raise BusError(f"{ros_type}: not a CDR payload ({len(payload)} bytes)")
    try:
        msg = typestore().deserialize_cdr(payload, ros_type)
    except Exception as exc:  # rosbags raises SerdeError, struct.error, UnicodeDecodeError...
        raise BusError(f"{ros_type}: malformed CDR ({len(payload)} bytes): {exc}") from exc
    expected = len(typestore().serialize_cdr(msg, ros_type, little_endian=payload[1] == 1))
    if not expected <= len(payload) <= expected + _MAX_CDR_PADDING:
        raise BusError(f"{ros_type}: {len(payload)} bytes where {expected} were expected")
    return msg


def encode_twist(
    twist: Twist2D,
    twist_type: TwistType = TwistType.TWIST,
    *,
    stamp_ns: int = 0,
    frame_id: str = "base_link",
) -> bytes:
    """CDR bytes of geometry_msgs/msg/Twist (52 bytes) or TwistStamped (header stamp_ns [ns since
    the UNIX epoch], frame_id). Refuses non-finite twists: they must never reach a robot.

    Packed with ``struct`` (the bytes rosbags makes, checked by the tests): a twist goes out
    every hop, and rosbags' message objects cost ~40 us there against ~2 us."""
    if not twist.is_finite():
        raise BusError(f"refusing to encode a non-finite twist: {twist}")
    values = (twist.linear_x, twist.linear_y, 0.0, 0.0, 0.0, twist.angular_z)
    if twist_type is TwistType.TWIST:
        return _TWIST_STRUCT.pack(CDR_LE_HEADER, *values)
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    name = frame_id.encode() + b"\x00"
    pad = -(12 + len(name)) % 8  # the float64s align to 8 after the encapsulation header
    try:
        header = struct.pack("<4siII", CDR_LE_HEADER, sec, nanosec, len(name))
    except struct.error as exc:
        raise BusError(f"stamp {stamp_ns} ns does not fit a ROS 2 Time: {exc}") from exc
    return header + name + bytes(pad) + _VALUES_STRUCT.pack(*values)


_TWIST_STRUCT = struct.Struct("<4s6d")
_VALUES_STRUCT = struct.Struct("<6d")


def decode_twist(
    payload: bytes, twist_type: TwistType = TwistType.TWIST, *, stamp: float = 0.0
) -> Twist2D:
    """Twist2D (base frame, REP 103) from CDR bytes; ``stamp`` [s] is set by the caller (receive
    time). linear.z, angular.x/y are dropped (a planar base cannot use them), but a message
    with any non-finite field is untrustworthy as a whole: its Twist2D is then all NaN, which
    every receiver refuses and counts."""
    msg = _deserialize(payload, ros_type_of(twist_type))
    twist = msg if twist_type is TwistType.TWIST else msg.twist
    values = (
        twist.linear.x,
        twist.linear.y,
        twist.linear.z,
        twist.angular.x,
        twist.angular.y,
        twist.angular.z,
    )
    if not all(math.isfinite(v) for v in values):
        return Twist2D(math.nan, math.nan, math.nan, stamp=stamp)
    return Twist2D(
        float(twist.linear.x), float(twist.linear.y), float(twist.angular.z), stamp=stamp
    )


def decode_twist_stamp_ns(payload: bytes) -> int:
    """header.stamp [ns] of a TwistStamped payload."""
    return stamp_ns_of(_deserialize(payload, TWIST_STAMPED).header)


def _covariance(diagonal: float) -> np.ndarray:
    return np.eye(6, dtype=np.float64).reshape(36) * diagonal


def encode_odometry(
    pose: Pose2D,
    twist: Twist2D,
    *,
    stamp_ns: int = 0,
    frame_id: str = "odom",
    child_frame_id: str = "base_link",
) -> bytes:
    """CDR nav_msgs/msg/Odometry: pose in ``frame_id``, twist in ``child_frame_id`` (the base
    frame), zero covariances (a simulated base knows its pose exactly)."""
    types = typestore().types
    odom = types[ODOMETRY](
        header=_header(stamp_ns, frame_id),
        child_frame_id=child_frame_id,
        pose=types["geometry_msgs/msg/PoseWithCovariance"](
            pose=_pose_msg(pose), covariance=_covariance(0.0)
        ),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](
            twist=_twist_msg(twist), covariance=_covariance(0.0)
        ),
    )
    return _serialize(odom, ODOMETRY)


def decode_odometry(payload: bytes) -> tuple[Pose2D, Twist2D, int]:
    """(pose, twist in the child frame, stamp [ns]) from CDR nav_msgs/msg/Odometry."""
    msg = _deserialize(payload, ODOMETRY)
    t = msg.twist.twist
    twist = Twist2D(float(t.linear.x), float(t.linear.y), float(t.angular.z))
    return _pose_from_msg(msg.pose.pose), twist, stamp_ns_of(msg.header)


def encode_pose_stamped(pose: Pose2D, *, stamp_ns: int = 0, frame_id: str = "odom") -> bytes:
    """CDR geometry_msgs/msg/PoseStamped of a planar pose (yaw as a z-axis quaternion)."""
    msg = typestore().types[POSE_STAMPED](header=_header(stamp_ns, frame_id), pose=_pose_msg(pose))
    return _serialize(msg, POSE_STAMPED)


def decode_pose_stamped(payload: bytes) -> tuple[Pose2D, int]:
    """(pose, stamp [ns]) from CDR geometry_msgs/msg/PoseStamped."""
    msg = _deserialize(payload, POSE_STAMPED)
    return _pose_from_msg(msg.pose), stamp_ns_of(msg.header)


# --- rmw_zenoh attachment ----------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RmwAttachment:
    """rmw_zenoh_cpp per-sample attachment: sequence number (from 1), source timestamp [ns since
    the UNIX epoch], 16-byte publisher GID."""

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def encode(self) -> bytes:
        """33 bytes; equals ``zenoh.ext.z_serialize((Int64(seq), Int64(ts), gid))``."""
        if len(self.gid) != GID_SIZE:
            raise BusError(f"GID must be {GID_SIZE} bytes, got {len(self.gid)}")
        head = struct.pack("<qqB", self.sequence_number, self.source_timestamp_ns, GID_SIZE)
        return head + self.gid

    @classmethod
    def decode(cls, raw: bytes) -> RmwAttachment:
        if len(raw) != RMW_ATTACHMENT_SIZE or raw[16] != GID_SIZE:
            raise BusError(f"not an rmw_zenoh attachment ({len(raw)} bytes)")
        seq, stamp, _ = struct.unpack_from("<qqB", raw)
        return cls(seq, stamp, bytes(raw[17:]))


# --- JSON -------------------------------------------------------------------------------------


def _jsonable(value: Any) -> Any:
    """Plain JSON types; non-finite floats become null, enums their value, arrays lists."""
    if isinstance(value, enum.Enum):
        return _jsonable(value.value)
    if isinstance(value, bool | str | None):
        return value
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.ndarray):
        return [_jsonable(v) for v in value.tolist()]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    raise BusError(f"cannot encode {type(value).__name__} as JSON")


def _encode_json(schema: str, version: int, body: dict[str, Any]) -> bytes:
    if "schema" in body or "version" in body:
        raise BusError("'schema' and 'version' are reserved keys")
    doc = {"schema": schema, "version": version, **_jsonable(body)}
    return json.dumps(doc, allow_nan=False, separators=(",", ":")).encode()


def _decode_json(payload: bytes, schema: str, version: int) -> dict[str, Any]:
    try:
        doc = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BusError(f"{schema}: not JSON: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("schema") != schema:
        raise BusError(f"not a {schema} document")
    if doc.get("version") != version:
        raise BusError(f"{schema}: version {doc.get('version')!r}, expected {version}")
    return doc


def encode_status(status: dict[str, Any]) -> bytes:
    """JSON bytes of a service status (schema aural_servo.status, version 1)."""
    return _encode_json(STATUS_SCHEMA, STATUS_VERSION, status)


def decode_status(payload: bytes) -> dict[str, Any]:
    """The status dict (with ``schema`` and ``version``); BusError on another schema/version."""
    return _decode_json(payload, STATUS_SCHEMA, STATUS_VERSION)


def encode_base_state(state: dict[str, Any]) -> bytes:
    """JSON bytes of a base adapter's state (schema aural_servo.base_state, version 1)."""
    return _encode_json(BASE_STATE_SCHEMA, BASE_STATE_VERSION, state)


def decode_base_state(payload: bytes) -> dict[str, Any]:
    return _decode_json(payload, BASE_STATE_SCHEMA, BASE_STATE_VERSION)


def pose_to_dict(pose: Pose2D) -> dict[str, float]:
    return {"x": pose.x, "y": pose.y, "theta": pose.theta}


def pose_from_dict(doc: dict[str, Any]) -> Pose2D:
    try:
        return Pose2D(float(doc["x"]), float(doc["y"]), float(doc["theta"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise BusError(f"not a pose: {doc!r}") from exc


def twist_to_dict(twist: Twist2D) -> dict[str, float]:
    return {"linear_x": twist.linear_x, "linear_y": twist.linear_y, "angular_z": twist.angular_z}

"""Wire formats: CDR bytes pinned against rosbags and by hand, rmw_zenoh key and attachment,
schema-versioned JSON, strict rejection of malformed payloads."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore
from zenoh.ext import Int64, z_serialize

from service.bus import BusConfig, TwistType, TypeHashStyle, codec, key_layout
from service.bus.keys import ODOMETRY, POSE_STAMPED, TWIST, TWIST_STAMPED, TYPE_HASHES
from service.errors import BusError
from service.messages import Pose2D, TrackState, Twist2D

JAZZY = get_typestore(Stores.ROS2_JAZZY)

# geometry_msgs/msg/Twist(linear=(0.25, -0.125, 0), angular=(0, 0, 0.5)) as sent by ROS 2 on x86.
PINNED_TWIST_HEX = (
    "00010000"
    "000000000000d03f"
    "000000000000c0bf"
    "0000000000000000"
    "0000000000000000"
    "0000000000000000"
    "000000000000e03f"
)


def test_twist_cdr_bytes_are_pinned() -> None:
    raw = codec.encode_twist(Twist2D(0.25, -0.125, 0.5))
    assert raw.hex() == PINNED_TWIST_HEX
    assert raw == codec.CDR_LE_HEADER + struct.pack("<6d", 0.25, -0.125, 0.0, 0.0, 0.0, 0.5)
    assert len(raw) == codec.TWIST_CDR_SIZE == 52


def test_twist_decodes_with_rosbags_as_geometry_msgs_twist() -> None:
    msg = JAZZY.deserialize_cdr(codec.encode_twist(Twist2D(0.3, 0.1, -0.7)), TWIST)
    assert (msg.linear.x, msg.linear.y, msg.linear.z) == (0.3, 0.1, 0.0)
    assert (msg.angular.x, msg.angular.y, msg.angular.z) == (0.0, 0.0, -0.7)


def test_twist_stamped_carries_stamp_and_frame() -> None:
    stamp_ns = 1_765_000_000_123_456_789
    raw = codec.encode_twist(
        Twist2D(0.2, 0.0, 0.4), TwistType.TWIST_STAMPED, stamp_ns=stamp_ns, frame_id="base_link"
    )
    msg = JAZZY.deserialize_cdr(raw, TWIST_STAMPED)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_765_000_000, 123_456_789)
    assert msg.header.frame_id == "base_link"
    assert (msg.twist.linear.x, msg.twist.angular.z) == (0.2, 0.4)
    assert codec.decode_twist(raw, TwistType.TWIST_STAMPED) == Twist2D(0.2, 0.0, 0.4)
    assert codec.decode_twist_stamp_ns(raw) == stamp_ns


@pytest.mark.parametrize("frame_id", ["", "b", "base", "base_link", "robot_1/base_footprint"])
@pytest.mark.parametrize("stamp_ns", [0, 1_765_000_000_123_456_789, 999_999_999])
def test_twist_bytes_are_the_ones_rosbags_serialises(frame_id: str, stamp_ns: int) -> None:
    twist = Twist2D(0.2, -0.1, 0.4)
    types = JAZZY.types
    body = types[TWIST](
        linear=types["geometry_msgs/msg/Vector3"](x=0.2, y=-0.1, z=0.0),
        angular=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.4),
    )
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id
    )
    stamped = types[TWIST_STAMPED](header=header, twist=body)
    assert codec.encode_twist(twist) == bytes(JAZZY.serialize_cdr(body, TWIST))
    raw = codec.encode_twist(twist, TwistType.TWIST_STAMPED, stamp_ns=stamp_ns, frame_id=frame_id)
    assert raw == bytes(JAZZY.serialize_cdr(stamped, TWIST_STAMPED))
    assert codec.decode_twist(raw, TwistType.TWIST_STAMPED) == twist


def test_a_stamp_beyond_ros_time_is_a_bus_error() -> None:
    with pytest.raises(BusError, match="ROS 2 Time"):
        codec.encode_twist(Twist2D(0.1, 0.0, 0.0), TwistType.TWIST_STAMPED, stamp_ns=2**31 * 10**9)


@pytest.mark.parametrize("theta", [0.0, 0.7, -2.9, math.pi - 1e-9])
def test_odometry_and_pose_decode_with_rosbags(theta: float) -> None:
    pose, twist = Pose2D(1.5, -0.25, theta), Twist2D(0.1, 0.0, -0.3)
    odom = JAZZY.deserialize_cdr(
        codec.encode_odometry(pose, twist, stamp_ns=5_000_000_001, child_frame_id="base_link"),
        ODOMETRY,
    )
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
    assert (odom.header.stamp.sec, odom.header.stamp.nanosec) == (5, 1)
    q = odom.pose.pose.orientation
    assert (q.x, q.y) == (0.0, 0.0) and math.isclose(q.z**2 + q.w**2, 1.0)
    assert math.isclose(2 * math.atan2(q.z, q.w), theta, abs_tol=1e-12)
    assert (odom.pose.pose.position.x, odom.pose.pose.position.y) == (1.5, -0.25)
    assert (odom.twist.twist.linear.x, odom.twist.twist.angular.z) == (0.1, -0.3)
    stamped = JAZZY.deserialize_cdr(codec.encode_pose_stamped(pose, frame_id="map"), POSE_STAMPED)
    assert stamped.header.frame_id == "map" and stamped.pose.position.x == 1.5
    back, _ = codec.decode_pose_stamped(codec.encode_pose_stamped(pose))
    assert math.isclose(back.theta, theta, abs_tol=1e-12)


def _nan_twist() -> bytes:
    return codec.CDR_LE_HEADER + struct.pack("<6d", math.nan, 0, 0, 0, 0, 0.1)


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"\x00\x01",
        codec.CDR_LE_HEADER,
        bytes.fromhex(PINNED_TWIST_HEX)[:40],
        b"\x07\x07\x00\x00" + bytes.fromhex(PINNED_TWIST_HEX)[4:],
        bytes.fromhex(PINNED_TWIST_HEX) + bytes(8),
        b'{"linear": {"x": 1.0}}',
        bytes(range(256)),
    ],
    ids=["empty", "2B", "header-only", "truncated", "bad-header", "8B-too-long", "json", "junk"],
)
def test_malformed_twists_raise_bus_error(payload: bytes) -> None:
    with pytest.raises(BusError):
        codec.decode_twist(payload)


def test_non_finite_twist_decodes_as_non_finite_and_is_never_encoded() -> None:
    assert not codec.decode_twist(_nan_twist()).is_finite()
    for bad in (Twist2D(math.nan, 0, 0), Twist2D(0, math.inf, 0), Twist2D(0, 0, -math.inf)):
        with pytest.raises(BusError):
            codec.encode_twist(bad)


def test_rmw_attachment_is_33_bytes_as_zenoh_ext_serialises_it() -> None:
    gid = bytes(range(16))
    att = codec.RmwAttachment(7, 1_765_000_000_000_000_001, gid)
    raw = att.encode()
    assert len(raw) == codec.RMW_ATTACHMENT_SIZE == 33
    assert raw == z_serialize((Int64(7), Int64(1_765_000_000_000_000_001), gid)).to_bytes()
    assert raw[:8] == (7).to_bytes(8, "little") and raw[16] == 0x10 and raw[17:] == gid
    assert codec.RmwAttachment.decode(raw) == att
    legacy = z_serialize(
        ("sequence_number", Int64(1), "source_timestamp", Int64(2), "source_gid", gid)
    )
    with pytest.raises(BusError):
        codec.RmwAttachment.decode(legacy.to_bytes())


@pytest.mark.parametrize("ros_type", [TWIST, TWIST_STAMPED, ODOMETRY, POSE_STAMPED])
def test_type_hashes_are_what_rosbags_computes(ros_type: str) -> None:
    assert TYPE_HASHES[ros_type] == JAZZY.hash_rihs01(ros_type)


def test_rmw_zenoh_keys_are_exact() -> None:
    rmw = key_layout(BusConfig(ros_transport="rmw_zenoh", namespace="robot1", ros_domain_id=3))
    assert rmw.cmd_vel == (
        "3/robot1/cmd_vel/geometry_msgs::msg::dds_::Twist_/"
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    )
    assert rmw.odom.startswith("3/robot1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc97dc7")
    root = key_layout(BusConfig(ros_transport="rmw_zenoh", namespace=""))
    assert root.cmd_vel.startswith("0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_")
    humble = key_layout(
        BusConfig(
            ros_transport="rmw_zenoh",
            twist_type="twist_stamped",
            type_hash=TypeHashStyle.NOT_SUPPORTED,
        )
    )
    assert (
        humble.cmd_vel
        == "0/robot/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/TypeHashNotSupported"
    )


def test_bridge_key_layout() -> None:
    keys = key_layout(BusConfig(namespace="/bot1/"))
    assert (keys.cmd_vel, keys.status, keys.odom, keys.pose) == (
        "bot1/cmd_vel",
        "bot1/status",
        "bot1/odom",
        "bot1/pose",
    )
    assert keys.base_state == "bot1/base/state" and keys.service_alive == "bot1/alive/service"
    assert keys.adapter_alive("sim") == "bot1/alive/adapter/sim"
    assert key_layout(BusConfig(namespace="")).cmd_vel == "cmd_vel"


def test_status_json_is_schema_versioned_and_strict() -> None:
    status = {
        "tau": np.array([1e-4, math.nan]),
        "state": [TrackState.TRACKING, TrackState.LOST],
        "rank": np.int64(3),
        "condition_number": math.inf,
        "holding": None,
    }
    doc = codec.decode_status(codec.encode_status(status))
    assert doc["schema"] == codec.STATUS_SCHEMA and doc["version"] == 1
    assert doc["tau"] == [1e-4, None] and doc["state"] == ["tracking", "lost"]
    assert doc["rank"] == 3 and doc["condition_number"] is None and doc["holding"] is None
    with pytest.raises(BusError):
        codec.decode_status(codec.encode_base_state({"x": 1}))
    with pytest.raises(BusError):
        codec.decode_status(b'{"schema": "aural_servo.status", "version": 2}')
    with pytest.raises(BusError):
        codec.encode_status({"version": 3})
    with pytest.raises(BusError):
        codec.decode_status(b"\xff\xfe")

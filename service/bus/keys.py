"""Key expressions of aural-servo on Zenoh, all under one namespace.

======================================== ===================================================
key                                      payload
======================================== ===================================================
``<ns>/cmd_vel``                         CDR Twist or TwistStamped (bridge mode)
``<dom>/<ns>/cmd_vel/<type>/<hash>``     the same + 33-byte attachment (rmw_zenoh mode)
``<ns>/status``                          JSON, schema ``aural_servo.status``
``<ns>/odom``                            CDR nav_msgs/msg/Odometry of the base
``<ns>/pose``                            CDR geometry_msgs/msg/PoseStamped of the base
``<ns>/base/state``                      JSON, ``aural_servo.base_state``: poses, counters
``<ns>/alive/service``                   liveliness token of the service
``<ns>/alive/adapter/<name>``            liveliness token of each base adapter
``<ns>/alive/speaker/<k>``               liveliness token of the speaker node of source k
``<ns>/identification/schedule``         JSON, ``aural_servo.identification_schedule``
======================================== ===================================================

In rmw_zenoh mode ``odom`` and ``pose`` also take the rmw_zenoh form.
"""

from __future__ import annotations

from dataclasses import dataclass

from service.bus.config import BusConfig, RosTransport, TwistType, TypeHashStyle

TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"

# RIHS01 type hashes (rosbags hash_rihs01, same in the Humble..Rolling stores); pinned by a test.
TYPE_HASHES = {
    TWIST: "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    TWIST_STAMPED: "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    ODOMETRY: "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    POSE_STAMPED: "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
}
HUMBLE_TYPE_HASH = "TypeHashNotSupported"


def dds_type_name(ros_type: str) -> str:
    """'geometry_msgs/msg/Twist' -> 'geometry_msgs::msg::dds_::Twist_' (the DDS mangled name)."""
    package, kind, name = ros_type.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def rmw_zenoh_key(domain_id: int, topic: str, ros_type: str, hash_style: TypeHashStyle) -> str:
    """rmw_zenoh_cpp data key: '<domain>/<topic without leading />/<dds type>/<type hash>'."""
    hash_chunk = TYPE_HASHES[ros_type] if hash_style is TypeHashStyle.RIHS01 else HUMBLE_TYPE_HASH
    return f"{domain_id}/{topic.strip('/')}/{dds_type_name(ros_type)}/{hash_chunk}"


def _join(*chunks: str) -> str:
    return "/".join(c for c in chunks if c)


@dataclass(frozen=True)
class KeyLayout:
    """Every key of one namespace. ``cmd_vel``, ``odom`` and ``pose`` follow the ROS transport."""

    namespace: str
    cmd_vel: str
    status: str
    odom: str
    pose: str
    base_state: str
    alive_prefix: str
    service_alive: str

    def adapter_alive(self, name: str) -> str:
        """Liveliness token key of the adapter called ``name``."""
        return f"{self.alive_prefix}/adapter/{name}"

    def speaker_alive(self, index: int) -> str:
        """Liveliness token key of the speaker node playing source ``index`` (1-based)."""
        return f"{self.alive_prefix}/speaker/{index}"

    def all_keys(self) -> str:
        """A key expression that matches everything of ours (rmw_zenoh data keys excepted)."""
        return _join(self.namespace, "**")


def key_layout(config: BusConfig) -> KeyLayout:
    """The key layout of ``config`` (namespace, ROS transport, twist type, domain, hash style)."""
    ns = config.namespace
    twist_type = TWIST if config.twist_type is TwistType.TWIST else TWIST_STAMPED

    def ros_key(topic: str, ros_type: str) -> str:
        if config.ros_transport is RosTransport.RMW_ZENOH:
            return rmw_zenoh_key(config.ros_domain_id, _join(ns, topic), ros_type, config.type_hash)
        return _join(ns, topic)

    alive = _join(ns, "alive")
    return KeyLayout(
        namespace=ns,
        cmd_vel=ros_key("cmd_vel", twist_type),
        status=_join(ns, "status"),
        odom=ros_key("odom", ODOMETRY),
        pose=ros_key("pose", POSE_STAMPED),
        base_state=_join(ns, "base", "state"),
        alive_prefix=alive,
        service_alive=f"{alive}/service",
    )

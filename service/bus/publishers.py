"""Publishers of aural-servo: the twist (commands), the service status, the base's pose.

Commands go out with congestion control DROP (BLOCK stalled put() for seconds here), priority
REAL_TIME and express (no batching). In rmw_zenoh mode every ROS message carries the 33-byte
attachment rmw_zenoh_cpp requires (it drops samples without one).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from service.bus import codec
from service.bus.config import BusConfig, RosTransport, StampSource
from service.bus.keys import ODOMETRY, POSE_STAMPED, key_layout
from service.messages import Pose2D, Twist2D

WallClockNs = Callable[[], int]


def wait_for_matching(publisher: zenoh.Publisher, timeout: float) -> bool:
    """Block until ``publisher`` has at least one matching subscriber, or ``timeout`` [s] passes;
    returns whether it matched. Declarations propagate asynchronously: call this before the
    first put whose delivery matters."""
    matched = threading.Event()

    def on_status(status: zenoh.MatchingStatus) -> None:
        if status.matching:
            matched.set()

    listener = publisher.declare_matching_listener(on_status)
    try:
        return publisher.matching_status.matching or matched.wait(timeout)
    finally:
        listener.undeclare()


def declare_liveliness(session: zenoh.Session, key: str) -> zenoh.LivelinessToken:
    """A liveliness token on ``key``: it disappears when undeclared, when the session closes or
    when the process dies (other sessions see a DELETE)."""
    return session.liveliness().declare_token(key)


class _Publisher:
    """A declared Zenoh publisher with our QoS; context manager, ``close()`` undeclares."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        encoding: zenoh.Encoding,
        priority: zenoh.Priority,
    ) -> None:
        self.key = key
        self._pub = session.declare_publisher(
            key,
            encoding=encoding,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=priority,
            express=True,
        )

    @property
    def matching(self) -> bool:
        """Whether some subscriber currently matches the key."""
        return bool(self._pub.matching_status.matching)

    def wait_for_matching(self, timeout: float) -> bool:
        return wait_for_matching(self._pub, timeout)

    def _put(self, payload: bytes, attachment: bytes | None = None) -> None:
        self._pub.put(payload, attachment=attachment)

    def close(self) -> None:
        self._pub.undeclare()

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _RosPublisher(_Publisher):
    """Publisher of one ROS 2 type: CDR payload, plus the rmw_zenoh attachment (sequence from 1,
    wall-clock timestamp, a random 16-byte GID fixed for the publisher's life) in that mode."""

    def __init__(
        self,
        session: zenoh.Session,
        config: BusConfig,
        key: str,
        ros_type: str,
        priority: zenoh.Priority,
        wall_clock_ns: WallClockNs,
    ) -> None:
        encoding = zenoh.Encoding.APPLICATION_CDR.with_schema(ros_type)
        super().__init__(session, key, encoding, priority)
        codec.typestore()  # load it now (~0.1 s), not in the first real-time put
        self._rmw = config.ros_transport is RosTransport.RMW_ZENOH
        self._stamped = config.stamp_source is StampSource.WALL_CLOCK
        self._wall_clock_ns = wall_clock_ns
        self.gid = os.urandom(codec.GID_SIZE)
        self.sequence_number = 0

    def _stamp_ns(self) -> int:
        return self._wall_clock_ns() if self._stamped else 0

    def _put_ros(self, payload: bytes) -> None:
        attachment = None
        if self._rmw:
            self.sequence_number += 1
            attachment = codec.RmwAttachment(
                self.sequence_number, self._wall_clock_ns(), self.gid
            ).encode()
        self._put(payload, attachment)


class TwistPublisher(_RosPublisher):
    """Publishes base-frame twists on the layout's ``cmd_vel`` key (Twist or TwistStamped CDR).

    ``publish`` raises BusError for a non-finite twist (nothing is sent).
    """

    def __init__(
        self,
        session: zenoh.Session,
        bus_config: BusConfig,
        *,
        wall_clock_ns: WallClockNs = time.time_ns,
    ) -> None:
        ros_type = codec.ros_type_of(bus_config.twist_type)
        key = key_layout(bus_config).cmd_vel
        super().__init__(
            session, bus_config, key, ros_type, zenoh.Priority.REAL_TIME, wall_clock_ns
        )
        self._twist_type = bus_config.twist_type
        self._frame_id = bus_config.base_frame_id

    def publish(self, twist: Twist2D) -> None:
        """Send ``twist`` (base frame, REP 103, [m/s, m/s, rad/s]); stamps use the wall clock."""
        payload = codec.encode_twist(
            twist, self._twist_type, stamp_ns=self._stamp_ns(), frame_id=self._frame_id
        )
        self._put_ros(payload)


class PosePublisher:
    """Publishes a base's pose as CDR nav_msgs/Odometry (``odom``) and geometry_msgs/PoseStamped
    (``pose``), in the odom frame, with the same QoS as commands but priority DATA_HIGH."""

    def __init__(
        self,
        session: zenoh.Session,
        bus_config: BusConfig,
        *,
        wall_clock_ns: WallClockNs = time.time_ns,
    ) -> None:
        keys = key_layout(bus_config)
        prio = zenoh.Priority.DATA_HIGH
        self._odom = _RosPublisher(session, bus_config, keys.odom, ODOMETRY, prio, wall_clock_ns)
        self._pose = _RosPublisher(
            session, bus_config, keys.pose, POSE_STAMPED, prio, wall_clock_ns
        )
        self._frame = bus_config.odom_frame_id
        self._child = bus_config.base_frame_id

    def publish(self, pose: Pose2D, twist: Twist2D) -> None:
        """``pose`` of the base in the odom frame [m, m, rad]; ``twist`` applied, base frame."""
        stamp = self._odom._stamp_ns()
        self._odom._put_ros(
            codec.encode_odometry(
                pose, twist, stamp_ns=stamp, frame_id=self._frame, child_frame_id=self._child
            )
        )
        self._pose._put_ros(codec.encode_pose_stamped(pose, stamp_ns=stamp, frame_id=self._frame))

    def close(self) -> None:
        self._odom.close()
        self._pose.close()


class StatusPublisher(_Publisher):
    """Publishes the service status as schema-versioned JSON on ``<ns>/status``."""

    def __init__(self, session: zenoh.Session, bus_config: BusConfig) -> None:
        super().__init__(
            session,
            key_layout(bus_config).status,
            zenoh.Encoding.APPLICATION_JSON.with_schema(codec.STATUS_SCHEMA),
            zenoh.Priority.DATA,
        )

    def publish(self, status: dict[str, Any]) -> None:
        """``status``: per-source tau [s], confidence, track state, error norm [s], rank,
        condition number, latency [s], reason for holding ... (JSON-able values; NaN -> null)."""
        self._put(codec.encode_status(status))


class BaseStatePublisher(_Publisher):
    """Publishes a base adapter's state as schema-versioned JSON on ``<ns>/base/state``."""

    def __init__(self, session: zenoh.Session, bus_config: BusConfig) -> None:
        super().__init__(
            session,
            key_layout(bus_config).base_state,
            zenoh.Encoding.APPLICATION_JSON.with_schema(codec.BASE_STATE_SCHEMA),
            zenoh.Priority.DATA_HIGH,
        )

    def publish(self, state: dict[str, Any]) -> None:
        self._put(codec.encode_base_state(state))

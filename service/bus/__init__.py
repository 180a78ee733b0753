"""The Zenoh bus: session, key layout, wire formats, publishers and the twist subscriber.

Typical use on the service side::

    with open_session(bus_config) as session, TwistPublisher(session, bus_config) as twists:
        twists.publish(Twist2D(0.2, 0.0, 0.1))

Lower floors never import this package; adapters and the pipeline runner do.
"""

from service.bus.config import (
    BusConfig,
    RosTransport,
    SessionMode,
    StampSource,
    TwistType,
    TypeHashStyle,
)
from service.bus.keys import KeyLayout, key_layout
from service.bus.publishers import (
    BaseStatePublisher,
    PosePublisher,
    StatusPublisher,
    TwistPublisher,
    declare_liveliness,
    wait_for_matching,
)
from service.bus.session import build_zenoh_config, open_session
from service.bus.subscriber import TwistCounts, TwistSubscriber

__all__ = [
    "BaseStatePublisher",
    "BusConfig",
    "KeyLayout",
    "PosePublisher",
    "RosTransport",
    "SessionMode",
    "StampSource",
    "StatusPublisher",
    "TwistCounts",
    "TwistPublisher",
    "TwistSubscriber",
    "TwistType",
    "TypeHashStyle",
    "build_zenoh_config",
    "declare_liveliness",
    "key_layout",
    "open_session",
    "wait_for_matching",
]

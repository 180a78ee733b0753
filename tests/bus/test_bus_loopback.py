"""Real Zenoh sessions on 127.0.0.1: what our publishers put on the wire, what the twist
subscriber keeps, liveliness."""

from __future__ import annotations

import math
import struct
import threading
import time

import pytest
import zenoh
from bus_helpers import SampleSink, peer_pair
from rosbags.typesys import Stores, get_typestore

from service.bus import (
    BusConfig,
    StatusPublisher,
    TwistPublisher,
    TwistSubscriber,
    codec,
    declare_liveliness,
    key_layout,
    open_session,
)
from service.bus.keys import TWIST
from service.errors import BusError
from service.messages import Twist2D
from tests.helpers.net import endpoint, free_port

pytestmark = pytest.mark.zenoh
JAZZY = get_typestore(Stores.ROS2_JAZZY)


def test_twist_bytes_decode_with_rosbags_and_carry_realtime_qos() -> None:
    pub_conf, sub_conf = peer_pair(free_port(), namespace="bot")
    sink = SampleSink()
    with open_session(pub_conf) as a, open_session(sub_conf) as b:
        b.declare_subscriber("bot/**", sink)
        with TwistPublisher(a, pub_conf) as twists:
            assert twists.wait_for_matching(5.0)
            twists.publish(Twist2D(0.25, -0.05, 0.6))
            key, payload, attachment, sample = sink.wait_for(1)[0]
    assert key == "bot/cmd_vel" and attachment is None
    msg = JAZZY.deserialize_cdr(payload, TWIST)
    assert (msg.linear.x, msg.linear.y, msg.angular.z) == (0.25, -0.05, 0.6)
    assert sample.priority == zenoh.Priority.REAL_TIME
    assert sample.congestion_control == zenoh.CongestionControl.DROP
    assert sample.express is True


def test_rmw_zenoh_key_and_attachment() -> None:
    pub_conf, sub_conf = peer_pair(free_port(), ros_transport="rmw_zenoh", namespace="bot")
    sink = SampleSink()
    with open_session(pub_conf) as a, open_session(sub_conf) as b:
        b.declare_subscriber("0/bot/**", sink)
        with TwistPublisher(a, pub_conf) as twists:
            assert twists.wait_for_matching(5.0)
            before = time.time_ns()
            published = 0
            # commands go out with congestion control DROP: on a loaded host one of a burst
            # may be dropped (seen once in CI), so each is published until it arrives
            while (got := len(sink.samples)) < 3 and published < 10:
                twists.publish(Twist2D(0.1 * got, 0.0, 0.0))
                published += 1
                sink.reaches(got + 1, 1.0)
            after = time.time_ns()
            samples = sink.wait_for(3)
    expected_key = key_layout(pub_conf).cmd_vel
    assert expected_key == (
        "0/bot/cmd_vel/geometry_msgs::msg::dds_::Twist_/"
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    )
    attachments = [codec.RmwAttachment.decode(att) for _, _, att, _ in samples]
    assert [k for k, *_ in samples] == [expected_key] * 3
    assert [len(att) for _, _, att, _ in samples] == [33] * 3
    sequence = [a.sequence_number for a in attachments]  # one per publication, drops skipped
    assert sequence[0] >= 1 and sequence == sorted(set(sequence)) and sequence[-1] == published
    assert all(before <= a.source_timestamp_ns <= after for a in attachments)
    assert len({a.gid for a in attachments}) == 1 and len(attachments[0].gid) == 16
    assert JAZZY.deserialize_cdr(samples[2][1], TWIST).linear.x == pytest.approx(0.2)


def test_twist_subscriber_latest_wins_and_counts_bad_payloads() -> None:
    pub_conf, sub_conf = peer_pair(free_port())
    with (
        open_session(pub_conf) as a,
        open_session(sub_conf) as b,
        TwistSubscriber(b, sub_conf) as twists,
        TwistPublisher(a, pub_conf) as pub,
    ):
        assert pub.wait_for_matching(5.0)
        raw = a.declare_publisher(key_layout(pub_conf).cmd_vel)
        raw.put(b"garbage")
        raw.put(codec.CDR_LE_HEADER + struct.pack("<6d", math.nan, 0, 0, 0, 0, 0))
        raw.put(codec.CDR_LE_HEADER + struct.pack("<6d", 0, 0, 0, 0, 0, math.inf))
        assert twists.wait_for(lambda c: c.received == 3, 5.0)
        assert twists.take() is None and twists.latest() is None
        for i in range(20):  # each until it arrives: DROP congestion control may drop one
            for _ in range(5):
                pub.publish(Twist2D(0.01 * i, 0.0, 0.0))
                if twists.wait_for(lambda c, n=i + 1: c.accepted == n, 1.0):
                    break
        assert twists.wait_for(lambda c: c.accepted == 20, 5.0)
        counts = twists.counts()
        newest = twists.take()
        assert twists.take() is None
    assert (counts.received, counts.malformed, counts.non_finite) == (23, 1, 2)
    assert newest is not None and newest.linear_x == pytest.approx(0.19)
    assert newest.stamp > 0  # receive time on the monotonic clock


def test_non_finite_twist_is_never_published() -> None:
    pub_conf, sub_conf = peer_pair(free_port())
    sink = SampleSink()
    with open_session(pub_conf) as a, open_session(sub_conf) as b:
        b.declare_subscriber("**", sink)
        with TwistPublisher(a, pub_conf) as pub:
            assert pub.wait_for_matching(5.0)
            with pytest.raises(BusError):
                pub.publish(Twist2D(math.nan, 0.0, 0.0))
            pub.publish(Twist2D(0.1, 0.0, 0.0))
            samples = sink.wait_for(1)
    assert len(samples) == 1 and codec.decode_twist(samples[0][1]).linear_x == 0.1


def test_status_is_json_on_the_status_key() -> None:
    pub_conf, sub_conf = peer_pair(free_port())
    sink = SampleSink()
    with open_session(pub_conf) as a, open_session(sub_conf) as b:
        b.declare_subscriber(key_layout(sub_conf).status, sink)
        with StatusPublisher(a, pub_conf) as status:
            assert status.wait_for_matching(5.0)
            status.publish({"error_norm": 1.5e-5, "rank": 3, "holding": "lost_source"})
            _, payload, _, sample = sink.wait_for(1)[0]
    doc = codec.decode_status(payload)
    assert doc["rank"] == 3 and doc["holding"] == "lost_source"
    assert str(sample.encoding).startswith("application/json")


def test_liveliness_token_appears_and_vanishes() -> None:
    pub_conf, sub_conf = peer_pair(free_port())
    keys = key_layout(pub_conf)
    events: list[tuple[str, str]] = []
    changed = threading.Condition()

    def on_alive(sample: zenoh.Sample) -> None:
        with changed:
            events.append((str(sample.key_expr), str(sample.kind)))
            changed.notify_all()

    with open_session(pub_conf) as a, open_session(sub_conf) as b:
        b.liveliness().declare_subscriber(keys.alive_prefix + "/**", on_alive, history=True)
        token = declare_liveliness(a, keys.service_alive)
        with changed:
            assert changed.wait_for(lambda: len(events) == 1, 5.0)
        token.undeclare()
        with changed:
            assert changed.wait_for(lambda: len(events) == 2, 5.0)
    assert events == [
        ("robot/alive/service", "SampleKind.PUT"),
        ("robot/alive/service", "SampleKind.DELETE"),
    ]


def test_opening_on_a_busy_port_is_a_bus_error() -> None:
    listener, _ = peer_pair(free_port())
    with open_session(listener), pytest.raises(BusError, match="cannot open"):  # noqa: SIM117
        with open_session(listener):
            pass


@pytest.mark.parametrize(
    "fields", [{"ros_transport": "rmw_zenoh"}, {"twist_type": "twist_stamped"}]
)
def test_twist_subscriber_reads_every_wire_variant(fields: dict[str, object]) -> None:
    pub_conf, sub_conf = peer_pair(free_port(), **fields)
    with (
        open_session(pub_conf) as a,
        open_session(sub_conf) as b,
        TwistSubscriber(b, sub_conf) as twists,
        TwistPublisher(a, pub_conf) as pub,
    ):
        assert pub.wait_for_matching(5.0)
        pub.publish(Twist2D(-0.1, 0.05, 0.25))
        assert twists.wait_for(lambda c: c.accepted == 1, 5.0)
        got = twists.take()
    assert got is not None and got.as_array().tolist() == [-0.1, 0.05, 0.25]


def test_a_client_started_before_its_router_waits_for_it() -> None:
    port = free_port()
    client = BusConfig(connect=(endpoint(port),))  # connect_timeout_s None: wait for ever
    opened = threading.Event()
    failure: list[BaseException] = []

    def open_client() -> None:
        try:
            with open_session(client):
                opened.set()
        except BaseException as exc:  # reported to the test thread
            failure.append(exc)

    waiter = threading.Thread(target=open_client, daemon=True)
    waiter.start()
    assert not opened.wait(1.0)  # no router yet: the client is still waiting
    router = BusConfig(mode="router", listen=(endpoint(port),))
    with open_session(router):
        assert opened.wait(10.0), failure
        waiter.join(10.0)
    assert not failure

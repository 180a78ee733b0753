"""Garbage on the twist key: the simulated base (its AdapterRunner, on a real Zenoh link on
127.0.0.1) stays stopped, counts every payload as malformed or non-finite, and still obeys the
next valid command."""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Iterator

import pytest
import zenoh

from adapters.runner import AdapterRunner
from adapters.sim_base import SimBase
from service.bus import (
    BusConfig,
    SessionMode,
    TwistPublisher,
    codec,
    key_layout,
    open_session,
    wait_for_matching,
)
from service.bus.config import TwistType
from service.messages import Pose2D, Twist2D
from tests.helpers.net import free_port

pytestmark = [pytest.mark.zenoh, pytest.mark.timeout(60)]

HEADER = codec.CDR_LE_HEADER
MALFORMED = {
    "empty": b"",
    "one byte": b"\x00",
    "text": b"linear_x=0.2",
    "json": codec.encode_status({"linear_x": 0.2}),
    "truncated CDR": HEADER + struct.pack("<3d", 0.2, 0.0, 0.0),
    "CDR with trailing bytes": HEADER + struct.pack("<6d", 0.2, 0, 0, 0, 0, 0) + b"\x01" * 9,
    "TwistStamped on a Twist key": codec.encode_twist(
        Twist2D(0.2, 0.0, 0.0), TwistType.TWIST_STAMPED, stamp_ns=1, frame_id="base_link"
    ),
    "Odometry on the twist key": codec.encode_odometry(Pose2D(1, 2, 0), Twist2D(0.2, 0, 0)),
    "random 1 MiB": bytes(range(256)) * 4096,
}
NON_FINITE = {
    "NaN linear x": HEADER + struct.pack("<6d", math.nan, 0, 0, 0, 0, 0),
    "+Inf linear y": HEADER + struct.pack("<6d", 0, math.inf, 0, 0, 0, 0),
    "-Inf angular z": HEADER + struct.pack("<6d", 0, 0, 0, 0, 0, -math.inf),
}
UNUSED_AXIS_NAN = HEADER + struct.pack("<6d", 0.2, 0, math.nan, 0, 0, 0)  # linear.z = NaN


class Ticks:
    """on_tick callback of the runner: wait for the base to run a number of periods."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.count = 0

    def __call__(self, runner: AdapterRunner) -> None:
        with self._cond:
            self.count += 1
            self._cond.notify_all()

    def wait_until(self, predicate, timeout: float = 5.0) -> bool:
        with self._cond:
            return self._cond.wait_for(predicate, timeout)


@pytest.fixture
def rig() -> Iterator[tuple[AdapterRunner, zenoh.Session, BusConfig, Ticks]]:
    """The base listening as a peer on a free loopback port; the sender connects to it."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    base_bus = BusConfig(mode=SessionMode.PEER, listen=(endpoint,), connect=())
    sender_bus = BusConfig(mode=SessionMode.PEER, listen=(), connect=(endpoint,))
    stop = threading.Event()
    with open_session(base_bus) as base_session, open_session(sender_bus) as sender:
        base = SimBase(start=Pose2D(1.0, 1.0, 0.0), start_time=time.monotonic())
        with AdapterRunner(base_session, base_bus, base) as runner:
            ticks = Ticks()
            thread = threading.Thread(target=runner.run, args=(stop, ticks), daemon=True)
            thread.start()
            try:
                yield runner, sender, sender_bus, ticks
            finally:
                stop.set()
                thread.join(5)


def test_garbage_is_counted_and_the_base_stays_stopped(rig) -> None:
    runner, sender, bus, ticks = rig
    key = key_layout(bus).cmd_vel
    with TwistPublisher(sender, bus) as valid:
        assert valid.wait_for_matching(10)
        start = runner.adapter.pose
        # BLOCK and one payload at a time: under load a burst of large puts may be dropped on
        # the way (the test is about what the base does with what it receives)
        publisher = sender.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)
        for sent, payload in enumerate((*MALFORMED.values(), *NON_FINITE.values()), start=1):
            publisher.put(payload)
            assert runner.subscriber.wait_for(lambda c, n=sent: c.received == n, 10), (
                runner.subscriber.counts()
            )
        counts = runner.subscriber.counts()
        assert (counts.malformed, counts.non_finite, counts.accepted) == (
            len(MALFORMED),
            len(NON_FINITE),
            0,
        )
        seen = ticks.count
        assert ticks.wait_until(lambda: ticks.count >= seen + 5)  # a few periods on it all
        assert runner.adapter.pose == start  # not a micrometre
        assert runner.adapter.twist.as_array().tolist() == [0.0, 0.0, 0.0]
        assert runner.adapter.governor.reason.value == "no_command"
        publisher.undeclare()
        # the subscriber survived: a valid command still moves the base
        valid.publish(Twist2D(0.2, 0.0, 0.0))
        assert runner.subscriber.wait_for(lambda c: c.accepted == 1, 10)
        assert ticks.wait_until(lambda: runner.adapter.pose.x > start.x)


def test_nan_in_an_axis_the_base_does_not_use_is_rejected_too(rig) -> None:
    runner, sender, bus, _ = rig
    publisher = sender.declare_publisher(key_layout(bus).cmd_vel)
    try:
        assert wait_for_matching(publisher, 10)
        publisher.put(UNUSED_AXIS_NAN)
        assert runner.subscriber.wait_for(lambda c: c.received == 1, 10)
        counts = runner.subscriber.counts()
        assert (counts.non_finite, counts.accepted) == (1, 0), counts
    finally:
        publisher.undeclare()

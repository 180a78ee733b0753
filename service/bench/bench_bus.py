"""``aural-servo bench bus``: publish -> receive latency of twists on loopback, two processes.

This process publishes with :class:`TwistPublisher` (a peer listening on a free 127.0.0.1 port);
a spawned process receives with :class:`TwistSubscriber` (decode, finiteness check, latest-wins
store). Each message carries its sequence number in linear.x; both sides read CLOCK_MONOTONIC,
which is one clock for the whole machine, so the latency is one-way. Variants run side by side in
the same run: Twist (bridge key), TwistStamped, rmw_zenoh (key + 33-byte attachment), and raw
Zenoh bytes with no codec on either side as the floor.
"""

from __future__ import annotations

import argparse
import multiprocessing
import multiprocessing.connection
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from service.bus.config import BusConfig, SessionMode
from service.bus.keys import key_layout
from service.bus.publishers import TwistPublisher, wait_for_matching
from service.bus.session import open_session
from service.bus.subscriber import TwistSubscriber
from service.cli.common import non_negative_float, positive_int
from service.errors import BusError
from service.messages import Twist2D

# --- receiving process (spawned) ------------------------------------------------------------


@dataclass(frozen=True)
class Variant:
    """One wire format to measure: BusConfig fields, or raw bytes without our codec."""

    name: str
    fields: dict[str, object] = field(default_factory=dict)
    raw: bool = False

    def config(self, base: BusConfig) -> BusConfig:
        return BusConfig.model_validate({**base.model_dump(), **self.fields})


VARIANTS = (
    Variant("raw zenoh (no codec)", raw=True),
    Variant("Twist (bridge key)"),
    Variant("TwistStamped", {"twist_type": "twist_stamped"}),
    Variant("rmw_zenoh Twist", {"ros_transport": "rmw_zenoh"}),
)


class _Log:
    """(sequence number, monotonic receive time) of every sample, and a 'got them all' event."""

    def __init__(self, expected: int) -> None:
        self.seqs: list[int] = []
        self.times: list[float] = []
        self.expected = expected
        self.done = threading.Event()

    def add(self, seq: int, at: float) -> None:
        self.seqs.append(seq)
        self.times.append(at)
        if len(self.seqs) >= self.expected:
            self.done.set()


def _measure(session: zenoh.Session, base: BusConfig, variant: Variant, log: _Log) -> object:
    config = variant.config(base)
    if variant.raw:

        def on_raw(sample: zenoh.Sample) -> None:
            at = time.monotonic()
            log.add(int(struct.unpack_from("<d", sample.payload.to_bytes(), 4)[0]), at)

        return session.declare_subscriber(key_layout(config).cmd_vel, on_raw)

    def on_twist(twist: Twist2D) -> None:
        log.add(int(twist.linear_x), twist.stamp)

    return TwistSubscriber(session, config, listener=on_twist)


def receive(conn: multiprocessing.connection.Connection, endpoint: str) -> None:
    """Serve variants named by the parent until it sends None."""
    base = BusConfig(mode=SessionMode.PEER, connect=(endpoint,), namespace="bench")
    by_name = {v.name: v for v in VARIANTS}
    with open_session(base) as session:
        while (request := conn.recv()) is not None:
            name, count = request
            log = _Log(count)
            subscriber = _measure(session, base, by_name[name], log)
            conn.send("ready")
            conn.recv()  # "sent": the parent has published everything
            log.done.wait(timeout=1.0)  # grace for samples still in flight (DROP may lose some)
            conn.send((list(log.seqs), list(log.times)))
            if isinstance(subscriber, TwistSubscriber):
                subscriber.close()
            else:
                subscriber.undeclare()


# --- publishing process -----------------------------------------------------------------------


@dataclass(frozen=True)
class Result:
    """One variant: latencies [s] of the received messages, publish() CPU times [s], counts."""

    name: str
    latencies: np.ndarray
    put_times: np.ndarray
    sent: int

    def line(self) -> str:
        lat, put = self.latencies * 1e6, self.put_times * 1e6
        if lat.size == 0:
            return f"{self.name:<22} received 0/{self.sent}"
        return (
            f"{self.name:<22} {np.median(lat):8.0f} {np.percentile(lat, 99):8.0f} "
            f"{lat.max():8.0f}   {np.median(put):6.1f} {np.percentile(put, 99):6.1f}   "
            f"{lat.size}/{self.sent}"
        )


def register(benches: argparse._SubParsersAction) -> None:
    p = benches.add_parser("bus", help="twist publish -> receive latency on loopback (2 processes)")
    p.add_argument("--count", type=positive_int, default=1000, help="messages per variant")
    p.add_argument("--interval", type=non_negative_float, default=0.001,
                   help="pacing between puts [s]")
    p.set_defaults(handler=lambda args: main(args.count, args.interval))


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _publish_all(
    session: zenoh.Session, base: BusConfig, variant: Variant, count: int, interval: float
) -> tuple[np.ndarray, np.ndarray]:
    """Send ``count`` twists (linear.x = sequence number); returns (send times, put CPU times)."""
    config = variant.config(base)
    sent, put = np.zeros(count), np.zeros(count)
    pace = threading.Event()
    if variant.raw:
        pub = session.declare_publisher(
            key_layout(config).cmd_vel,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        if not wait_for_matching(pub, 10.0):
            raise BusError("the receiving process never subscribed")
        for i in range(count):
            sent[i] = time.monotonic()
            pub.put(b"\x00\x01\x00\x00" + struct.pack("<6d", float(i), 0, 0, 0, 0, 0))
            put[i] = time.monotonic() - sent[i]
            pace.wait(interval)
        pub.undeclare()
        return sent, put
    with TwistPublisher(session, config) as twists:
        if not twists.wait_for_matching(10.0):
            raise BusError("the receiving process never subscribed")
        for i in range(count):
            sent[i] = time.monotonic()
            twists.publish(Twist2D(float(i), 0.0, 0.0))
            put[i] = time.monotonic() - sent[i]
            pace.wait(interval)
    return sent, put


def _run_variant(
    session: zenoh.Session,
    conn: multiprocessing.connection.Connection,
    base: BusConfig,
    variant: Variant,
    count: int,
    interval: float,
) -> Result:
    conn.send((variant.name, count))
    if not conn.poll(30.0) or conn.recv() != "ready":
        raise BusError("the receiving process did not get ready")
    sent, put = _publish_all(session, base, variant, count, interval)
    conn.send("sent")
    if not conn.poll(30.0):
        raise BusError("the receiving process did not report")
    seqs, received = conn.recv()
    seqs = np.asarray(seqs, dtype=int)
    latencies = np.asarray(received) - sent[seqs] if seqs.size else np.zeros(0)
    return Result(variant.name, latencies, put, count)


def main(count: int = 1000, interval: float = 0.001) -> int:
    """Run every variant and print median / p99 / max latency [us] and put() cost [us]."""
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    base = BusConfig(mode=SessionMode.PEER, listen=(endpoint,), connect=(), namespace="bench")
    ctx = multiprocessing.get_context("spawn")  # fork after a Zenoh session is opened hangs
    ours, theirs = ctx.Pipe()
    with open_session(base) as session:
        receiver = ctx.Process(target=receive, args=(theirs, endpoint), daemon=True)
        receiver.start()
        try:
            results = [_run_variant(session, ours, base, v, count, interval) for v in VARIANTS]
            ours.send(None)
        finally:
            receiver.join(timeout=10)
            if receiver.is_alive():
                receiver.kill()
    print(
        f"twist publish -> receive on 127.0.0.1, 2 processes, {count} messages per variant, "
        f"one every {interval * 1e3:g} ms"
    )
    print(
        f"{'variant':<22} {'median':>8} {'p99':>8} {'max':>8}   {'put med':>6} {'p99':>6}   "
        "received   [us]"
    )
    for result in results:
        print(result.line())
    return 0

"""The latency bench's Zenoh link: real sessions on 127.0.0.1 (a router, a subscriber, a
publisher), and the split of a hop's latency into its compute and its Zenoh leg."""

from __future__ import annotations

import time

import pytest

from service.bench.bench_daemon import Latencies, _free_port, _twist_link
from service.bus import BusConfig, SessionMode
from service.messages import Twist2D


def test_every_twist_put_on_the_link_is_received_after_its_put_started() -> None:
    port = _free_port()
    bus = BusConfig(mode=SessionMode.CLIENT, connect=(f"tcp/127.0.0.1:{port}",))
    before: list[float] = []
    with _twist_link(bus, port) as (publish, received, started):
        for _ in range(5):
            before.append(time.monotonic())
            publish(Twist2D.zero(before[-1]))
            time.sleep(0.01)
    # leaving the link waited for the twists still on their way
    assert len(received) == len(started) == 5
    assert all(a <= s <= got for a, s, got in zip(before, started, received, strict=True))


def test_the_zenoh_leg_is_received_less_put() -> None:
    latencies = Latencies(received=[1.5e-3, 2.0e-3], put=[1.0e-3, 0.5e-3], lost=0)
    assert latencies.transport == pytest.approx([0.5e-3, 1.5e-3])

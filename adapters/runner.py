"""The runner that wires a base adapter to the bus.

Per tick: take the newest twist from the subscriber (latest wins), hand it to the adapter,
``step`` the adapter, publish its pose (CDR Odometry on ``<ns>/odom``, PoseStamped on
``<ns>/pose``) and its state (JSON on ``<ns>/base/state``). While the runner exists, a
liveliness token ``<ns>/alive/adapter/<name>`` says the adapter is up.

Real time: ``run(stop)`` ticks at ``rate_hz`` on the monotonic clock (the adapter's clock is
mapped onto it). Lockstep: the caller calls ``tick(dt)`` with its simulation clock, and
commands are stamped with the adapter's time when they are picked up.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable

import zenoh

from adapters.base import BaseAdapter
from adapters.config import ClockMode, RunnerConfig
from service.bus.config import BusConfig
from service.bus.keys import key_layout
from service.bus.publishers import BaseStatePublisher, PosePublisher, declare_liveliness
from service.bus.subscriber import TwistSubscriber
from service.errors import ConfigError
from service.messages import Pose2D


class AdapterRunner:
    """Subscribe, apply at a fixed rate, publish the pose; see the module docstring."""

    def __init__(
        self,
        session: zenoh.Session,
        bus_config: BusConfig,
        adapter: BaseAdapter,
        config: RunnerConfig | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config or RunnerConfig()
        self.adapter = adapter
        self._clock = clock
        self._offset = adapter.time - clock()  # adapter clock = clock() + offset (real time)
        self.subscriber = TwistSubscriber(session, bus_config, clock=clock)
        self._poses = PosePublisher(session, bus_config)
        self._states = BaseStatePublisher(session, bus_config)
        alive = key_layout(bus_config).adapter_alive(self.config.name)
        self._token = declare_liveliness(session, alive)
        self.ticks = 0

    def tick(self, dt: float) -> Pose2D:
        """One control period of ``dt`` [s]: apply the newest command, step, publish."""
        command = self.subscriber.take()
        if command is not None:
            if self.config.clock is ClockMode.REALTIME:
                now = command.stamp + self._offset
            else:
                now = self.adapter.time
            self.adapter.apply(command, now)
        pose = self.adapter.step(dt)
        self._publish()
        self.ticks += 1
        return pose

    def _publish(self) -> None:
        self._poses.publish(self.adapter.pose, self.adapter.twist)
        state = self.adapter.state()
        state["name"] = self.config.name
        state["counts"] = dataclasses.asdict(self.subscriber.counts())
        self._states.publish(state)

    def run(
        self,
        stop: threading.Event,
        on_tick: Callable[[AdapterRunner], None] | None = None,
    ) -> None:
        """Tick at ``rate_hz`` until ``stop`` is set (real-time mode only), calling ``on_tick``
        after each tick. An overrun is not caught up with a burst: the schedule restarts."""
        if self.config.clock is not ClockMode.REALTIME:
            raise ConfigError("run() needs clock=realtime; drive a lockstep runner with tick(dt)")
        period = 1.0 / self.config.rate_hz
        deadline = self._clock()
        while True:
            deadline += period
            if stop.wait(max(0.0, deadline - self._clock())):
                return
            now = self._clock()
            if now - deadline > period:
                deadline = now
            self.tick(max(0.0, now + self._offset - self.adapter.time))
            if on_tick is not None:
                on_tick(self)

    def close(self) -> None:
        """Undeclare the liveliness token, the subscriber and the publishers."""
        self._token.undeclare()
        self.subscriber.close()
        self._poses.close()
        self._states.close()

    def __enter__(self) -> AdapterRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""The twist subscriber used by base adapters: latest command wins, bad payloads are counted.

Zenoh calls ``_on_sample`` on its own thread; the adapter reads the latest command with
``take()`` from its control loop. Nothing a publisher sends can raise out of the callback.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from service.bus import codec
from service.bus.config import BusConfig
from service.bus.keys import key_layout
from service.messages import Twist2D

Clock = Callable[[], float]


@dataclass(frozen=True)
class TwistCounts:
    """Samples seen on the twist key since the subscriber was declared.

    received: every sample; accepted: decoded and finite; malformed: not a CDR twist;
    non_finite: decoded but with NaN or infinite values (ignored).
    """

    received: int = 0
    accepted: int = 0
    malformed: int = 0
    non_finite: int = 0


class TwistSubscriber:
    """Subscribes to the layout's ``cmd_vel`` key and keeps only the newest finite twist.

    Each accepted Twist2D carries ``stamp`` = receive time on ``clock`` [s] (monotonic by
    default). ``listener``, if given, is called with every accepted twist on Zenoh's thread.
    """

    def __init__(
        self,
        session: zenoh.Session,
        bus_config: BusConfig,
        *,
        clock: Clock = time.monotonic,
        listener: Callable[[Twist2D], None] | None = None,
    ) -> None:
        self.key = key_layout(bus_config).cmd_vel
        self._twist_type = bus_config.twist_type
        self._clock = clock
        self._listener = listener
        self._cond = threading.Condition()
        self._counts = TwistCounts()
        self._latest: Twist2D | None = None
        self._fresh = False
        codec.typestore()  # load it now (~0.1 s), not while decoding the first command
        self._sub = session.declare_subscriber(self.key, self._on_sample)

    def _count(self, **increments: int) -> None:
        c = self._counts
        self._counts = TwistCounts(
            received=c.received + 1,
            accepted=c.accepted + increments.get("accepted", 0),
            malformed=c.malformed + increments.get("malformed", 0),
            non_finite=c.non_finite + increments.get("non_finite", 0),
        )

    def _on_sample(self, sample: zenoh.Sample) -> None:
        now = self._clock()
        try:
            twist = codec.decode_twist(sample.payload.to_bytes(), self._twist_type, stamp=now)
        except Exception:  # BusError, or whatever a hostile payload triggers: never escape
            twist = None
        with self._cond:
            if twist is None:
                self._count(malformed=1)
            elif not twist.is_finite():
                self._count(non_finite=1)
                twist = None
            else:
                self._count(accepted=1)
                self._latest, self._fresh = twist, True
            self._cond.notify_all()
        if twist is not None and self._listener is not None:
            self._listener(twist)

    def take(self) -> Twist2D | None:
        """The newest accepted twist if it arrived since the last ``take``, else None."""
        with self._cond:
            twist, self._fresh = (self._latest if self._fresh else None), False
            return twist

    def latest(self) -> Twist2D | None:
        """The newest accepted twist (whether taken or not), None before the first."""
        with self._cond:
            return self._latest

    def counts(self) -> TwistCounts:
        with self._cond:
            return self._counts

    def wait_for(self, predicate: Callable[[TwistCounts], bool], timeout: float) -> bool:
        """Block until ``predicate(counts)`` holds or ``timeout`` [s] passes; returns it."""
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self._counts), timeout)

    def close(self) -> None:
        self._sub.undeclare()

    def __enter__(self) -> TwistSubscriber:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

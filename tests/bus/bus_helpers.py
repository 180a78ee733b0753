"""Helpers of the bus tests: loopback-only bus configurations and a sample sink."""

from __future__ import annotations

import threading

import zenoh

from service.bus import BusConfig, SessionMode
from tests.helpers.net import endpoint


def peer_pair(port: int, **fields: object) -> tuple[BusConfig, BusConfig]:
    """Two peers on a direct loopback link: the first listens on ``port``, the second connects."""
    listener = BusConfig(mode=SessionMode.PEER, listen=(endpoint(port),), connect=(), **fields)
    dialer = BusConfig(mode=SessionMode.PEER, listen=(), connect=(endpoint(port),), **fields)
    return listener, dialer


class SampleSink:
    """Callback for a raw Zenoh subscriber: keeps (key, payload, attachment, sample) tuples."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.samples: list = []

    def __call__(self, sample: zenoh.Sample) -> None:
        att = sample.attachment.to_bytes() if sample.attachment is not None else None
        with self._cond:
            self.samples.append((str(sample.key_expr), sample.payload.to_bytes(), att, sample))
            self._cond.notify_all()

    def reaches(self, n: int, timeout: float) -> bool:
        """Whether ``n`` samples have arrived within ``timeout`` [s]."""
        with self._cond:
            return self._cond.wait_for(lambda: len(self.samples) >= n, timeout)

    def wait_for(self, n: int, timeout: float = 5.0) -> list:
        with self._cond:
            assert self._cond.wait_for(lambda: len(self.samples) >= n, timeout), (
                f"{len(self.samples)} of {n} samples after {timeout} s"
            )
            return list(self.samples)

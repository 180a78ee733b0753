"""The dashboard's hub: bus messages in (from Zenoh's threads), server-sent events out.

``Feed`` is a plain object driven synchronously: ``on_status`` / ``on_base_state`` /
``on_twist`` / ``on_alive`` take raw payloads (a malformed one is counted, with its error, and
never raises), ``connect()`` gives a ``Client`` whose ``wait`` returns the encoded events due
to it. Each event is encoded once and shared by every client; a client that falls behind
loses its oldest events (counted), so a slow browser never holds up a bus callback.

Events (SSE ``event:`` names; data is JSON, times are the dashboard's wall clock [s]):
``status`` (views.status_view + ``t``, ``in_state_s``), ``pose`` (views.base_view + ``t``,
at most ``pose_rate_hz``), ``past`` (a status from before the page connected: the last
``history_s``), ``track`` (the trajectory so far, at connection), ``health`` (counters,
rates, ages, bus; made by ``health()`` on demand).
"""

from __future__ import annotations

import collections
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from service.dashboard.views import base_view, status_view, twist_check

Clock = Callable[[], float]
STATUS, BASE, TWIST = "status", "base", "cmd_vel"  # the streams counted
RATE_WINDOW_S = 2.0  # messages per second over this window [s]
MAX_ERROR_CHARS = 160


def sse(event: str, data: Any) -> bytes:
    """One server-sent event: ``event: <name>`` and one ``data:`` line of compact JSON."""
    body = json.dumps(data, separators=(",", ":"), allow_nan=False)
    return f"event: {event}\ndata: {body}\n\n".encode()


@dataclass
class StreamCounts:
    """Messages of one stream since the dashboard started: received, malformed (with the last
    error), receive times of the last RATE_WINDOW_S (for the rate) and of the last one."""

    received: int = 0
    malformed: int = 0
    last_error: str = ""
    last_time: float | None = None

    def __post_init__(self) -> None:
        self.times: collections.deque[float] = collections.deque()

    def seen(self, now: float) -> None:
        self.received += 1
        self.last_time = now
        self.times.append(now)
        self._trim(now)

    def _trim(self, now: float) -> None:
        while self.times and self.times[0] < now - RATE_WINDOW_S:
            self.times.popleft()

    def rate(self, now: float) -> float:
        """Messages per second over the last RATE_WINDOW_S [1/s]."""
        self._trim(now)
        return len(self.times) / RATE_WINDOW_S


class Client:
    """One connected page: a bounded queue of encoded events; ``dropped`` counts those lost
    because the page fell ``limit`` events behind."""

    def __init__(self, feed: Feed, limit: int) -> None:
        self._feed = feed
        self._events: collections.deque[bytes] = collections.deque()
        self._limit = limit
        self._cond = threading.Condition()
        self.dropped = 0
        self.closed = False

    def put(self, event: bytes) -> None:
        with self._cond:
            if len(self._events) >= self._limit:
                self._events.popleft()
                self.dropped += 1
            self._events.append(event)
            self._cond.notify()

    def wait(self, timeout: float) -> list[bytes]:
        """The events queued, waiting up to ``timeout`` [s] for one; [] on timeout or close."""
        with self._cond:
            self._cond.wait_for(lambda: self._events or self.closed, timeout)
            events = list(self._events)
            self._events.clear()
            return events

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify()
        self._feed.disconnect(self)


class Feed:
    """Bus messages -> events for every connected client (see the module docstring)."""

    def __init__(
        self,
        twist_type: Any,
        *,
        wall_clock: Clock = time.time,
        history_s: float = 30.0,
        pose_rate_hz: float = 20.0,
        track_points: int = 5000,
        client_limit: int = 1000,
    ) -> None:
        self._twist_type = twist_type
        self._clock = wall_clock
        self._history_s = history_s
        self._pose_period = 1.0 / pose_rate_hz
        self._client_limit = client_limit
        self._lock = threading.Lock()
        self._clients: list[Client] = []
        self._streams = {name: StreamCounts() for name in (STATUS, BASE, TWIST)}
        self._history: collections.deque[tuple[float, bytes]] = collections.deque()
        self._track: collections.deque[list[float]] = collections.deque(maxlen=track_points)
        self._last_pose_sent = -float("inf")
        self._state: tuple[str, str] | None = None
        self._state_since = 0.0
        self._alive: set[str] = set()
        self._bus: dict[str, Any] = {"routers": 0, "peers": 0, "session": "connecting"}
        self.started = self._clock()

    # --- bus side (Zenoh's threads) -----------------------------------------------------------

    def _malformed(self, stream: str, now: float, exc: Exception) -> None:
        with self._lock:
            counts = self._streams[stream]
            counts.seen(now)
            counts.malformed += 1
            counts.last_error = f"{type(exc).__name__}: {exc}"[:MAX_ERROR_CHARS]

    def on_status(self, payload: bytes) -> None:
        now = self._clock()
        try:
            view = status_view(payload)
        except Exception as exc:  # whatever a hostile payload triggers: counted, never raised
            self._malformed(STATUS, now, exc)
            return
        with self._lock:
            self._streams[STATUS].seen(now)
            key = (view["state"], view["reason"])
            if key != self._state:
                self._state, self._state_since = key, now
            view["t"] = now
            view["in_state_s"] = now - self._state_since
            event = sse(STATUS, view)
            self._history.append((now, sse("past", view)))
            while self._history and self._history[0][0] < now - self._history_s:
                self._history.popleft()
            self._broadcast(event)

    def on_base_state(self, payload: bytes) -> None:
        now = self._clock()
        try:
            view = base_view(payload)
        except Exception as exc:
            self._malformed(BASE, now, exc)
            return
        with self._lock:
            self._streams[BASE].seen(now)
            if now - self._last_pose_sent < self._pose_period:
                return
            self._last_pose_sent = now
            mic = view["mic_pose"]
            self._track.append([now, mic["x"], mic["y"]])
            view["t"] = now
            self._broadcast(sse("pose", view))

    def on_twist(self, payload: bytes) -> None:
        now = self._clock()
        try:
            twist_check(payload, self._twist_type)
        except Exception as exc:
            self._malformed(TWIST, now, exc)
            return
        with self._lock:
            self._streams[TWIST].seen(now)

    def on_alive(self, key: str, alive: bool) -> None:
        with self._lock:
            (self._alive.add if alive else self._alive.discard)(key)

    def set_bus(self, **bus: Any) -> None:
        """What the dashboard's own session sees: ``routers``, ``peers`` (counts), ``session``
        ("connecting", "open")."""
        with self._lock:
            self._bus.update(bus)

    def _broadcast(self, event: bytes) -> None:
        for client in self._clients:
            client.put(event)

    # --- page side (the server's threads) -----------------------------------------------------

    def connect(self) -> Client:
        """A new client, its queue primed with the last ``history_s`` of statuses and the
        trajectory so far."""
        client = Client(self, self._client_limit)
        with self._lock:
            client.put(sse("track", list(self._track)))
            for _, event in self._history:
                client.put(event)
            self._clients.append(client)
        return client

    def disconnect(self, client: Client) -> None:
        with self._lock:
            if client in self._clients:
                self._clients.remove(client)

    def health(self) -> dict[str, Any]:
        """Counters, rates [1/s] and ages [s] of each stream, the bus, the clients."""
        now = self._clock()
        with self._lock:
            streams = {
                name: {
                    "received": c.received,
                    "malformed": c.malformed,
                    "last_error": c.last_error,
                    "rate_hz": c.rate(now),
                    "age_s": None if c.last_time is None else now - c.last_time,
                }
                for name, c in self._streams.items()
            }
            return {
                "t": now,
                "streams": streams,
                "alive": sorted(self._alive),
                "bus": dict(self._bus),
                "clients": len(self._clients),
                "dropped_events": sum(c.dropped for c in self._clients),
            }

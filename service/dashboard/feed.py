"""The dashboard's hub: bus messages in (from Zenoh's threads), server-sent events out.

``Feed`` is a plain object driven synchronously: ``on_status`` / ``on_base_state`` /
``on_twist`` / ``on_alive`` take raw payloads (a malformed one is counted, with its error, and
never raises) and only queue the events they make; ``flush()`` (the server calls it when
``wait_pending`` says something is queued, at most at a fixed rate) hands what came since the
last one to every client as one batch, with a health event every ``health_period_s``;
``connect()`` gives a ``Client`` whose ``wait`` returns the encoded events due to it. Each
event is encoded once and shared by every client; a client that falls behind loses its oldest
events (counted), so a slow browser never holds up a bus callback.

Events (SSE ``event:`` names; data is JSON; times ``t`` are the dashboard's wall clock as it
was at start, carried on by the monotonic clock [s], so that a step of the wall clock (NTP at
boot) neither reorders the page's charts nor stops the history's trimming):
``status`` (a list of views.status_view + ``t``, ``in_state_s``, without the scene and the
service's ``time_s``: the statuses of one batch; the time in state starts again when the
state or reason changes, or when ``time_s`` goes back: a service started again), ``scene``
(the status's scene, when it changes and at connection),
``pose`` (views.base_view + ``t``, at most ``pose_rate_hz``), ``past`` (the same list of the
statuses of the last ``history_s``, at connection), ``track`` (the trajectory so far, at
connection), ``health`` (counters, rates, ages, bus: ``health()``).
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


def compact(data: Any) -> str:
    """``data`` as compact JSON (no NaN: the views hold None instead)."""
    return json.dumps(data, separators=(",", ":"), allow_nan=False)


def sse(event: str, data: Any) -> bytes:
    """One server-sent event: ``event: <name>`` and one ``data:`` line of compact JSON."""
    return sse_json(event, compact(data))


def sse_json(event: str, body: str) -> bytes:
    """One server-sent event of ``body``, JSON already encoded (one line)."""
    return f"event: {event}\ndata: {body}\n\n".encode()


def json_list(bodies: list[str]) -> str:
    """The JSON list of items already encoded."""
    return "[" + ",".join(bodies) + "]"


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

    def put(self, events: list[bytes]) -> None:
        """Queue ``events`` (one wake-up of the page's thread for all of them)."""
        with self._cond:
            self._events.extend(events)
            while len(self._events) > self._limit:
                self._events.popleft()
                self.dropped += 1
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
        clock: Clock = time.monotonic,
        history_s: float = 30.0,
        pose_rate_hz: float = 20.0,
        track_points: int = 5000,
        client_limit: int = 1000,
        health_period_s: float = 0.25,
    ) -> None:
        self._twist_type = twist_type
        self._clock = clock  # every interval: rates, ages, history, periods [s]
        self._to_wall = wall_clock() - clock()  # clock -> the times ``t`` sent [s]
        self._history_s = history_s
        self._pose_period = 1.0 / pose_rate_hz
        self._client_limit = client_limit
        self._health_period = health_period_s
        self._next_health = -float("inf")
        self._pending: list[bytes] = []
        self._queued = threading.Event()  # set: something waits for the next flush
        self._scene: dict[str, Any] | None = None
        self._lock = threading.Lock()
        self._clients: list[Client] = []
        self._streams = {name: StreamCounts() for name in (STATUS, BASE, TWIST)}
        self._history: collections.deque[tuple[float, str]] = collections.deque()
        self._statuses: list[str] = []  # the statuses since the last flush, encoded
        self._track: collections.deque[list[float]] = collections.deque(maxlen=track_points)
        self._last_pose_sent = -float("inf")
        self._state: tuple[str, str] | None = None
        self._state_since = 0.0
        self._service_time: float | None = None  # the last status's time_s [s]
        self._alive: set[str] = set()
        self._bus: dict[str, Any] = {"routers": 0, "peers": 0, "session": "connecting"}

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
            key, service_time = (view["state"], view["reason"]), view.pop("time_s")
            restarted = (service_time is not None and self._service_time is not None
                         and service_time < self._service_time)
            if key != self._state or restarted:  # a service started again: a new state
                self._state, self._state_since = key, now
            if service_time is not None:
                self._service_time = service_time
            scene = view.pop("scene")
            if scene is not None and scene != self._scene:
                self._scene = scene
                self._broadcast(sse("scene", scene))
            view["t"] = now + self._to_wall
            view["in_state_s"] = now - self._state_since
            body = compact(view)
            self._statuses.append(body)
            self._queued.set()
            self._history.append((now, body))
            while self._history and self._history[0][0] < now - self._history_s:
                self._history.popleft()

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
            self._track.append([now + self._to_wall, mic["x"], mic["y"]])
            view["t"] = now + self._to_wall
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
        self._pending.append(event)
        self._queued.set()

    # --- page side (the server's threads) -----------------------------------------------------

    def wait_pending(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for an event to flush; True when one is queued."""
        return self._queued.wait(timeout)

    def flush(self) -> int:
        """Hand the events made since the last call to every client, one batch each: the
        other events, then one ``status`` event (the list of the statuses since the last
        call), then a health event when one is due; the number of events handed over."""
        now = self._clock()
        health = [sse("health", self.health())] if now >= self._next_health else []
        if health:
            self._next_health = now + self._health_period
        with self._lock:
            self._queued.clear()
            statuses = [sse_json(STATUS, json_list(self._statuses))] if self._statuses else []
            batch, self._pending, self._statuses = self._pending + statuses + health, [], []
            if batch:
                for client in self._clients:
                    client.put(batch)
        return len(batch)

    def connect(self) -> Client:
        """A new client, its queue primed with the trajectory so far, the scene and one
        ``past`` event: the list of the statuses of the last ``history_s``."""
        client = Client(self, self._client_limit)
        with self._lock:
            scene = [] if self._scene is None else [sse("scene", self._scene)]
            past = sse_json("past", json_list([body for _, body in self._history]))
            client.put([sse("track", list(self._track)), *scene, past])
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
                "t": now + self._to_wall,
                "streams": streams,
                "alive": sorted(self._alive),
                "bus": dict(self._bus),
                "clients": len(self._clients),
                "dropped_events": sum(c.dropped for c in self._clients),
            }

"""``run_dashboard``: the web server, and a Zenoh session feeding it, until stopped.

The server starts first, so the page is there (saying "no data") while the session still waits
for its router. The session subscribes to the status, the base state, the twist and the
liveliness tokens; a client session reconnects by itself when its router comes back.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import zenoh

from service.bus import BusConfig, key_layout, open_session
from service.dashboard.feed import Feed
from service.dashboard.server import DashboardServer
from service.errors import ConfigError

log = logging.getLogger("aural_servo.dashboard")
BUS_POLL_S = 0.5  # how often the session's routers and peers are counted [s]


@dataclass(frozen=True)
class DashboardConfig:
    """host, port: where the page is served (port 0: a free one); bus: the session's config."""

    host: str = "127.0.0.1"
    port: int = 8080
    bus: BusConfig = field(default_factory=BusConfig)


def parse_http(text: str) -> tuple[str, int]:
    """'HOST:PORT' (IPv6 as '[::1]:PORT') -> (host, port); ConfigError when it is not one."""
    host, sep, port = text.rpartition(":")
    host = host.removeprefix("[").removesuffix("]")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ConfigError(f"--http {text!r}: expected HOST:PORT, e.g. 127.0.0.1:8080")
    return host, int(port)


def is_loopback(host: str) -> bool:
    """True for a name or address that only this machine reaches (localhost, 127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@contextlib.contextmanager
def serving(config: DashboardConfig, feed: Feed) -> Iterator[DashboardServer]:
    """The server of ``feed``, serving in a thread while the block runs."""
    try:
        server = DashboardServer((config.host, config.port), feed)
    except OSError as exc:
        raise ConfigError(
            f"cannot serve on {config.host}:{config.port}: {exc.strerror or exc}"
        ) from None
    if not is_loopback(config.host):
        log.warning("the dashboard is served beyond this machine, on %s", server.url)
    thread = threading.Thread(target=server.serve_forever, name="dashboard-http", daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.stop()
        thread.join(timeout=2.0)


@contextlib.contextmanager
def subscribed(session: zenoh.Session, bus: BusConfig, feed: Feed) -> Iterator[None]:
    """``feed`` fed from ``session`` while the block runs."""
    keys = key_layout(bus)

    def data(handler: Callable[[bytes], None]) -> Callable[[zenoh.Sample], None]:
        return lambda sample: handler(sample.payload.to_bytes())

    def on_alive(sample: zenoh.Sample) -> None:
        feed.on_alive(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

    subscribers = [
        session.declare_subscriber(keys.status, data(feed.on_status)),
        session.declare_subscriber(keys.base_state, data(feed.on_base_state)),
        session.declare_subscriber(keys.cmd_vel, data(feed.on_twist)),
        session.liveliness().declare_subscriber(
            keys.alive_prefix + "/**", on_alive, history=True
        ),
    ]
    try:
        yield
    finally:
        for subscriber in subscribers:
            subscriber.undeclare()


def run_dashboard(
    config: DashboardConfig,
    stop: threading.Event,
    on_ready: Callable[[str], None] | None = None,
) -> None:
    """Serve until ``stop`` is set; ``on_ready(url)`` once the page is served."""
    feed = Feed(config.bus.twist_type)
    with serving(config, feed) as server:
        if on_ready is not None:
            on_ready(server.url)
        if stop.is_set():
            return
        with open_session(config.bus) as session, subscribed(session, config.bus, feed):
            feed.set_bus(session="open")
            while not stop.wait(BUS_POLL_S):
                info = session.info
                feed.set_bus(routers=len(info.routers_zid()), peers=len(info.peers_zid()))

"""A client that waits for its router over a slow link: the Zenoh handshake takes longer than
one of the waiting client's wake-ups (``session.RETRY_S``). It used to be cut off at each
wake-up and restarted, so it never connected while a single ``zenoh.open`` would have; the
wait is now one open in a helper thread, joined in short waits (Ctrl-C still works: see
tests/bad_inputs/test_run_waiting_for_its_router.py)."""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from service.bus import BusConfig, SessionMode, open_session
from service.bus.session import RETRY_S
from tests.helpers.net import free_port

pytestmark = [pytest.mark.zenoh, pytest.mark.timeout(60)]

DELAY_S = 0.2  # each chunk through the link waits this long: the handshake takes > RETRY_S


class SlowLink(threading.Thread):
    """TCP relay 127.0.0.1:``port`` -> 127.0.0.1:``target`` that delays every chunk."""

    def __init__(self, target: int) -> None:
        super().__init__(daemon=True)
        self.target = target
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = int(self.server.getsockname()[1])

    def run(self) -> None:
        try:
            while True:
                near, _ = self.server.accept()
                far = socket.create_connection(("127.0.0.1", self.target))
                for a, b in ((near, far), (far, near)):
                    threading.Thread(target=self._pump, args=(a, b), daemon=True).start()
        except OSError:  # closed
            return

    @staticmethod
    def _pump(source: socket.socket, sink: socket.socket) -> None:
        try:
            while data := source.recv(65536):
                time.sleep(DELAY_S)
                sink.sendall(data)
        except OSError:
            pass
        finally:
            for end in (source, sink):
                with contextlib.suppress(OSError):
                    end.shutdown(socket.SHUT_RDWR)


@pytest.fixture
def slow_router() -> Iterator[int]:
    """A router on loopback behind a slow link; yields the link's port."""
    router_port = free_port()
    conf = zenoh.Config()
    for key, value in {
        "mode": "router",
        "listen/endpoints": [f"tcp/127.0.0.1:{router_port}"],
        "connect/endpoints": [],
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
    }.items():
        conf.insert_json5(key, json.dumps(value))
    router = zenoh.open(conf)
    link = SlowLink(router_port)
    link.start()
    try:
        yield link.port
    finally:
        link.server.close()
        router.close()


def _zenoh_file(path: Path, port: int) -> Path:
    path.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:' + str(port) + '"], '
        "timeout_ms: 6000 }, scouting: { multicast: { enabled: false }, "
        "gossip: { enabled: false } } }"
    )
    return path


@pytest.mark.parametrize("via_zenoh_file", [False, True])
def test_a_client_connects_over_a_link_slower_than_a_wake_up(
    slow_router: int, tmp_path: Path, via_zenoh_file: bool
) -> None:
    if via_zenoh_file:
        config = BusConfig(zenoh_config_file=_zenoh_file(tmp_path / "client.json5", slow_router))
    else:
        config = BusConfig(mode=SessionMode.CLIENT, connect=(f"tcp/127.0.0.1:{slow_router}",),
                           connect_timeout_s=6.0)
    started = time.monotonic()
    with open_session(config) as session:
        took = time.monotonic() - started
        assert session.info.routers_zid(), "connected to no router"
    assert RETRY_S < took < 6.0, took  # the handshake did outlast a wake-up

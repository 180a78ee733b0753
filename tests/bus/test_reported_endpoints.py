"""The mode and endpoints that ``base``, ``doctor`` and the bus errors print are those the Zenoh
session really uses, also when they come from a Zenoh JSON5 file (they used to be the defaults
of a session without a file: ``client, listen [], connect ['tcp/127.0.0.1:7447']``)."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from service.bus import BusConfig, SessionMode, open_session
from service.bus.session import resolved_endpoints
from service.errors import BusError
from tests.helpers.net import endpoint, free_port

pytestmark = [pytest.mark.zenoh, pytest.mark.timeout(60)]


def _peer_file(path: Path, listen: int, connect: int) -> Path:
    """A Zenoh file for a peer on loopback, scouting off (as the repro's peer.json5)."""
    path.write_text(
        f'{{ mode: "peer", listen: {{ endpoints: ["{endpoint(listen)}"] }},\n'
        f'  connect: {{ endpoints: ["{endpoint(connect)}"] }},\n'
        "  scouting: { multicast: { enabled: false }, gossip: { enabled: false } } }\n"
    )
    return path


def _accepts(port: int) -> bool:
    """Whether something on 127.0.0.1 accepts TCP connections on ``port``."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.settimeout(1.0)
        return probe.connect_ex(("127.0.0.1", port)) == 0


def test_endpoints_are_read_from_the_zenoh_file_and_the_session_uses_them(
    tmp_path: Path,
) -> None:
    listen, connect = free_port(), free_port()
    config = BusConfig(zenoh_config_file=_peer_file(tmp_path / "peer.json5", listen, connect))
    assert resolved_endpoints(config) == (
        SessionMode.PEER, (endpoint(listen),), (endpoint(connect),)
    )
    with open_session(config):
        assert _accepts(listen)


def test_fields_set_override_the_file_and_per_mode_lists_are_read_for_the_mode(
    tmp_path: Path,
) -> None:
    listen, connect, other = free_port(), free_port(), free_port()
    path = tmp_path / "per_mode.json5"
    path.write_text(
        f'{{ listen: {{ endpoints: {{ peer: ["{endpoint(listen)}"], '
        f'router: ["{endpoint(other)}"] }} }} }}\n'
    )
    # no mode in the file: Zenoh's own default, a peer
    assert resolved_endpoints(BusConfig(zenoh_config_file=path)) == (
        SessionMode.PEER, (endpoint(listen),), ()
    )
    ours = BusConfig(zenoh_config_file=path, mode=SessionMode.ROUTER, connect=(endpoint(connect),))
    assert resolved_endpoints(ours) == (
        SessionMode.ROUTER, (endpoint(other),), (endpoint(connect),)
    )


def test_open_error_names_the_endpoints_of_the_file(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = int(taken.getsockname()[1])
        config = BusConfig(zenoh_config_file=_peer_file(tmp_path / "taken.json5", port, port))
        with pytest.raises(BusError) as caught, open_session(config):
            pass
    assert f"(peer, listen ['{endpoint(port)}'], connect ['{endpoint(port)}'])" in str(
        caught.value
    )


def test_base_prints_the_endpoints_of_its_zenoh_file(tmp_path: Path) -> None:
    listen, connect = free_port(), free_port()
    path = _peer_file(tmp_path / "peer.json5", listen, connect)
    command = [sys.executable, "-m", "service", "base", "--sim", "--zenoh-config", str(path),
               "--print-every", "0", "--duration", "1"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        first, up = proc.stdout.readline(), proc.stdout.readline()
        assert up.startswith("sim base up"), (first, up, proc.stderr)
        assert _accepts(listen)  # the session listens where the line says
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()  # ours, by pid
            proc.wait()
    assert first.strip() == (
        f"sim base (holonomic): peer, listen ['{endpoint(listen)}'], "
        f"connect ['{endpoint(connect)}']"
    )


def test_doctor_reports_the_session_of_its_zenoh_file(tmp_path: Path) -> None:
    """A peer of the test listens where the file connects: doctor reaches it, and says so
    with the file's mode and endpoints."""
    listen, connect = free_port(), free_port()
    path = _peer_file(tmp_path / "peer.json5", listen, connect)
    config = tmp_path / "cz.toml"
    config.write_text(f'[bus]\nzenoh_config_file = "{path}"\n')
    there = BusConfig(mode=SessionMode.PEER, listen=(endpoint(connect),), connect=())
    with open_session(there):
        result = subprocess.run(
            [sys.executable, "-m", "service", "doctor", "--config", str(config)],
            capture_output=True, text=True, timeout=60,
        )
    lines = [line for line in result.stdout.splitlines() if " zenoh: " in line]
    assert lines == [
        f"ok   zenoh: peer session (Zenoh file {path}), listen ['{endpoint(listen)}'], "
        f"connect ['{endpoint(connect)}']: 0 router(s), 1 peer(s) reachable"
    ], result.stdout + result.stderr

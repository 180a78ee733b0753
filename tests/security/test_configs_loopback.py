"""Nothing shipped in deploy/ listens beyond loopback, except the one example made for a LAN.

Every JSON5 file is parsed by zenoh 1.10 itself (``zenoh.Config.from_file``), which also proves
it is a valid Zenoh configuration. Two of them are then opened for real and the sockets of this
process are read back from /proc.
"""

from __future__ import annotations

import ipaddress
import json
import os
import re
from pathlib import Path

import pytest
import zenoh
from security_helpers import DEPLOY, ZENOH_DIR, load_shipped, tls_overrides

from tests.helpers.net import free_port

pytestmark = [pytest.mark.zenoh, pytest.mark.timeout(60)]

LAN_EXAMPLE = "robot-peer-lan.json5"
SHIPPED = {
    "loopback.json5",
    LAN_EXAMPLE,
    "router-tls-acl.json5",
    "service-tls-client.json5",
    "base-tls-client.json5",
}
CONFIGS = sorted(path.name for path in ZENOH_DIR.glob("*.json5"))
UNITS = sorted(path.name for path in (DEPLOY / "systemd").glob("*.service"))
_ENDPOINT = re.compile(r"\b(?:tcp|udp|tls|quic|ws)/(\[[^\]]+\]|[^\s:/\"']+):\d+")


def _host(endpoint: str) -> str:
    """'tls/[::1]:7447#iface=lo' -> '::1'; 'tcp/localhost:7447' -> 'localhost'."""
    address = endpoint.split("/", 1)[1].split("#", 1)[0]
    return address.rsplit(":", 1)[0].strip("[]")


def _is_loopback(host: str) -> bool:
    return host == "localhost" or ipaddress.ip_address(host).is_loopback


def _endpoints(config: zenoh.Config, section: str) -> list[str]:
    mode = json.loads(config.get_json("mode"))
    value = json.loads(config.get_json(f"{section}/endpoints"))
    return value.get(mode, []) if isinstance(value, dict) else value


def test_every_shipped_config_is_found() -> None:
    """Guard against a vacuous pass: the glob sees exactly the files this suite knows."""
    assert set(CONFIGS) == SHIPPED
    assert set(UNITS) == {
        "aural-servo.service",
        "aural-servo-base.service",
        "aural-servo-router.service",
    }


@pytest.mark.parametrize("name", CONFIGS)
def test_config_parses_with_zenoh_and_scouts_nothing(name: str) -> None:
    """Valid for zenoh 1.10; multicast and gossip scouting explicitly off; admin space closed."""
    config = zenoh.Config.from_file(str(ZENOH_DIR / name))
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("scouting/gossip/enabled")) is False
    assert json.loads(config.get_json("adminspace/enabled")) is False
    # Endpoints given as plain lists: the library default (a per-mode dict, tcp/[::]) is not used.
    assert isinstance(json.loads(config.get_json("listen/endpoints")), list)


@pytest.mark.parametrize("name", [n for n in CONFIGS if n != LAN_EXAMPLE])
def test_config_listens_and_connects_on_loopback_only(name: str) -> None:
    """All endpoints of every config but the LAN example are 127.0.0.1, ::1 or localhost."""
    config = zenoh.Config.from_file(str(ZENOH_DIR / name))
    endpoints = _endpoints(config, "listen") + _endpoints(config, "connect")
    assert endpoints, "a config with no endpoint at all cannot be checked"
    assert [e for e in endpoints if not _is_loopback(_host(e))] == []


def test_lan_example_listens_on_one_specific_address() -> None:
    """The LAN example names one unicast address, never 0.0.0.0 / [::] (every interface)."""
    config = zenoh.Config.from_file(str(ZENOH_DIR / LAN_EXAMPLE))
    listen = _endpoints(config, "listen")
    assert len(listen) == 1
    address = ipaddress.ip_address(_host(listen[0]))
    assert not address.is_unspecified and not address.is_multicast
    assert address in ipaddress.ip_network("192.0.2.0/24"), "placeholder must stay TEST-NET-1"


@pytest.mark.parametrize("name", UNITS)
def test_systemd_unit_endpoints_are_loopback(name: str) -> None:
    """Endpoints in a unit's command line or environment are loopback; files it names exist."""
    text = (DEPLOY / "systemd" / name).read_text()
    active = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#"))
    hosts = [match.group(1).strip("[]") for match in _ENDPOINT.finditer(active)]
    assert [host for host in hosts if not _is_loopback(host)] == []
    # The kernel enforces it as well: IP traffic to loopback only.
    allowed = re.findall(r"^IPAddressAllow=(.+)$", active, flags=re.MULTILINE)
    assert allowed == ["localhost"]
    assert re.findall(r"^IPAddressDeny=(.+)$", active, flags=re.MULTILINE) == ["any"]
    for shipped in re.findall(r"/etc/aural-servo/zenoh/([\w.-]+\.json5)", text):
        assert (ZENOH_DIR / shipped).is_file(), f"{name} names a missing {shipped}"


def _socket_inodes() -> set[str]:
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:  # closed between listdir and readlink
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    return inodes


def _decode(hex_address: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address:
    """/proc/net address ('0100007F' or 32 hex digits), stored as host-order 32-bit words."""
    words = [bytes.fromhex(hex_address[i : i + 8])[::-1] for i in range(0, len(hex_address), 8)]
    return ipaddress.ip_address(b"".join(words))


def _sockets(inodes: set[str]) -> list[tuple[str, str, object]]:
    """(table, state, local address) of this process's sockets with the given inodes."""
    found = []
    for table in ("tcp", "tcp6", "udp", "udp6"):
        for line in Path(f"/proc/self/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                found.append((table, fields[3], _decode(fields[1].split(":")[0])))
    return found


def _open_and_inspect(config: zenoh.Config) -> list[tuple[str, str, object]]:
    """The sockets that opening a session from ``config`` adds to this process."""
    before = _socket_inodes()
    with zenoh.open(config):
        return _sockets(_socket_inodes() - before)


def test_loopback_config_opens_no_listening_socket_and_no_udp() -> None:
    """The development client, opened for real against a router on a free loopback port: it
    adds no listening socket and no multicast (UDP) socket, and connects over 127.0.0.1."""
    port = free_port()
    router = load_shipped(
        "loopback.json5",
        {
            "mode": "router",
            "listen/endpoints": [f"tcp/127.0.0.1:{port}"],
            "connect/endpoints": [],
        },
    )
    with zenoh.open(router):
        client = load_shipped("loopback.json5", {"connect/endpoints": [f"tcp/127.0.0.1:{port}"]})
        sockets = _open_and_inspect(client)
    assert [s for s in sockets if s[0].startswith("udp")] == []
    assert [s for s in sockets if s[1] == "0A"] == []  # 0A: TCP_LISTEN
    # Its connection (and the router's end of it, in this same process) on 127.0.0.1.
    assert sockets, "the client opened no socket at all"
    assert {address for _, _, address in sockets} == {ipaddress.ip_address("127.0.0.1")}


def test_router_config_listens_on_loopback_only(pki) -> None:
    """The TLS router, opened for real: its one listening socket is 127.0.0.1; no UDP socket."""
    port = free_port()
    config = load_shipped(
        "router-tls-acl.json5",
        {
            "listen/endpoints": [f"tls/127.0.0.1:{port}"],
            **tls_overrides(pki.ca.cert, pki.router, "listen"),
        },
    )
    sockets = _open_and_inspect(config)
    listening = [address for table, state, address in sockets if state == "0A"]
    assert listening == [ipaddress.ip_address("127.0.0.1")]
    assert [s for s in sockets if s[0].startswith("udp")] == []

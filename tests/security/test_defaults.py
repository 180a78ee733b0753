"""The bus defaults stay on loopback, and the shipped ACL knows every default key of the bus."""

from __future__ import annotations

import ipaddress
import json

import pytest
import zenoh
from security_helpers import ZENOH_DIR

from service.bus.config import BusConfig, SessionMode
from service.bus.keys import key_layout
from service.bus.session import build_zenoh_config

pytestmark = pytest.mark.zenoh


def _host(endpoint: str) -> str:
    return endpoint.split("/", 1)[1].split("#", 1)[0].rsplit(":", 1)[0].strip("[]")


@pytest.mark.parametrize("mode", [None, *SessionMode], ids=lambda m: getattr(m, "value", "unset"))
def test_bus_default_session_is_loopback_only(mode: SessionMode | None) -> None:
    """Without a Zenoh file, in every mode: endpoints on 127.0.0.1 only, no scouting."""
    config = build_zenoh_config(BusConfig(mode=mode))
    endpoints = json.loads(config.get_json("listen/endpoints"))
    endpoints += json.loads(config.get_json("connect/endpoints"))
    assert endpoints, "every mode listens or connects somewhere"
    assert all(ipaddress.ip_address(_host(e)).is_loopback for e in endpoints), endpoints
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("scouting/gossip/enabled")) is False


def _rule(rules: list[dict], rule_id: str) -> list[zenoh.KeyExpr]:
    (rule,) = [r for r in rules if r["id"] == rule_id]
    return [zenoh.KeyExpr(key) for key in rule["key_exprs"]]


def _covered(key: str, key_exprs: list[zenoh.KeyExpr]) -> bool:
    return any(ke.includes(zenoh.KeyExpr(key)) for ke in key_exprs)


def test_acl_delivers_every_default_key_and_lets_each_role_publish_its_own() -> None:
    """The ACL of router-tls-acl.json5 matches the bus's default key layout: a renamed key in
    service/bus/keys.py would otherwise be silently dropped by a deployed router."""
    acl = json.loads(
        zenoh.Config.from_file(str(ZENOH_DIR / "router-tls-acl.json5")).get_json("access_control")
    )
    rules = acl["rules"]
    keys = key_layout(BusConfig())
    adapter = keys.adapter_alive("sim_base")
    ours = [
        keys.cmd_vel,
        keys.status,
        keys.odom,
        keys.pose,
        keys.base_state,
        keys.service_alive,
        adapter,
    ]
    assert [k for k in ours if not _covered(k, _rule(rules, "deliver"))] == []
    assert all(_covered(k, _rule(rules, "watch")) for k in ours)
    assert all(_covered(k, _rule(rules, "command")) for k in (keys.cmd_vel, keys.status))
    assert _covered(keys.service_alive, _rule(rules, "service-alive"))
    assert all(_covered(k, _rule(rules, "report")) for k in (keys.odom, keys.pose, keys.base_state))
    assert _covered(adapter, _rule(rules, "adapter-alive"))
    # and the base may not command, nor the service report
    assert not _covered(keys.cmd_vel, _rule(rules, "report"))
    assert not _covered(keys.odom, _rule(rules, "command"))

"""Bus configuration: loopback-only defaults, scouting always off, a Zenoh file under our flags."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
from pydantic import ValidationError

from service.bus import BusConfig, SessionMode, build_zenoh_config
from service.bus.cli_args import add_bus_arguments, bus_config_from_args
from service.errors import ConfigError


def _get(config: BusConfig, key: str) -> object:
    return json.loads(build_zenoh_config(config).get_json(key))


def test_default_is_a_loopback_client_with_scouting_off() -> None:
    config = BusConfig()
    assert _get(config, "mode") == "client"
    assert _get(config, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _get(config, "listen/endpoints") == []
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "scouting/gossip/enabled") is False
    assert _get(config, "connect/timeout_ms") == -1


def test_router_defaults_to_listening_on_loopback_7447() -> None:
    config = BusConfig(mode=SessionMode.ROUTER)
    assert _get(config, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _get(config, "connect/endpoints") == []


def test_zenoh_file_is_read_and_our_fields_override_it(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(
        '{ mode: "peer", listen: { endpoints: ["tcp/127.0.0.1:17001"] },'
        " scouting: { multicast: { enabled: true }, gossip: { enabled: true } },"
        " transport: { unicast: { max_links: 3 } } }"
    )
    from_file = BusConfig(zenoh_config_file=path)
    assert _get(from_file, "mode") == "peer"
    assert _get(from_file, "listen/endpoints") == ["tcp/127.0.0.1:17001"]
    assert _get(from_file, "transport/unicast/max_links") == 3
    assert _get(from_file, "scouting/multicast/enabled") is False
    assert _get(from_file, "scouting/gossip/enabled") is False
    ours = BusConfig(zenoh_config_file=path, mode="client", connect=("tcp/127.0.0.1:17002",))
    assert _get(ours, "mode") == "client"
    assert _get(ours, "connect/endpoints") == ["tcp/127.0.0.1:17002"]


def test_missing_or_invalid_zenoh_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        build_zenoh_config(BusConfig(zenoh_config_file=tmp_path / "absent.json5"))
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ConfigError):
        build_zenoh_config(BusConfig(zenoh_config_file=bad))


@pytest.mark.parametrize(
    "fields",
    [
        {"listen": ("127.0.0.1:7447",)},
        {"connect": ("tcp/",)},
        {"namespace": "a b"},
        {"namespace": "x/*/y"},
        {"ros_domain_id": 300},
        {"base_frame_id": ""},
        {"unknown": 1},
    ],
)
def test_invalid_fields_are_refused(fields: dict[str, object]) -> None:
    with pytest.raises(ValidationError):
        BusConfig(**fields)


def test_cli_flags_make_a_bus_config_and_bad_ones_a_config_error() -> None:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    args = parser.parse_args(
        ["--mode", "peer", "-l", "tcp/127.0.0.1:17003", "--ros-transport", "rmw_zenoh"]
    )
    config = bus_config_from_args(args)
    assert config.mode is SessionMode.PEER and config.listen == ("tcp/127.0.0.1:17003",)
    assert config.connect is None and config.ros_transport.value == "rmw_zenoh"
    with pytest.raises(ConfigError, match="listen"):
        bus_config_from_args(parser.parse_args(["-l", "nowhere"]))


def test_a_zenoh_file_with_a_syntax_error_is_one_line_without_rust_locations(
    tmp_path: Path,
) -> None:
    from service.bus.session import open_session, zenoh_message

    bad = tmp_path / "bad.json5"
    bad.write_text('{ mode: "client",\n  scouting: { multicast: { enabled: tru } } }\n')
    with pytest.raises(ConfigError) as caught, open_session(BusConfig(zenoh_config_file=bad)):
        pass
    message = str(caught.value)
    assert message.startswith(f"invalid Zenoh configuration file {bad}: ")
    assert "\n" not in message and ".rs:" not in message
    rust = RuntimeError("Unable to connect to tcp/127.0.0.1:1! at /root/.cargo/git/checkouts/"
                        "zenoh/src/net/runtime/orchestrator.rs:388.")
    assert zenoh_message(rust) == "Unable to connect to tcp/127.0.0.1:1!."

"""Values that a configuration used to accept and that failed only later, or never: non-finite
numbers, an audio timeout shorter than two hops or of minutes, a simulated source outside its
room, Zenoh endpoints without a host or a usable port. Each is one ConfigError line from
``load_config`` naming the key's dotted path."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.bus.config import BusConfig
from service.config import load_config
from service.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
SIMULATION = ROOT / "deploy" / "config" / "simulation.toml"


def _refused(path: Path, *fragments: str) -> str:
    """The one-line ConfigError ``load_config(path)`` raises, checked for ``fragments``."""
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    message = str(caught.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    return message


NON_FINITE = [
    ("control", "max_linear_speed"),
    ("control", "gain"),
    ("supervisor", "audio_timeout_s"),
    ("supervisor", "converged_hold_s"),
    ("microphones", "offset_x_m"),
    ("identification", "seconds_per_source"),
    ("tdoa.gcc", "smear_budget_s"),
    ("tdoa.tracker", "lost_after_s"),
    ("bus", "connect_timeout_s"),
]


@pytest.mark.parametrize("value", ["inf", "-inf", "nan"])
@pytest.mark.parametrize(("section", "key"), NON_FINITE)
def test_non_finite_values_in_the_file_are_refused(
    tmp_path: Path, section: str, key: str, value: str
) -> None:
    path = tmp_path / "c.toml"
    path.write_text(f"[{section}]\n{key} = {value}\n")
    _refused(path, str(path), f"{section}.{key}", "finite number")


@pytest.mark.parametrize("value", ["inf", "nan", "-Infinity"])
def test_non_finite_environment_overrides_are_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, value: str
) -> None:
    """The review's repro: the twist reached -1.24 m/s with max_linear_speed = inf."""
    monkeypatch.setenv("AURAL_SERVO__CONTROL__MAX_LINEAR_SPEED", value)
    _refused(SIMULATION, "environment AURAL_SERVO__CONTROL__MAX_LINEAR_SPEED",
             "control.max_linear_speed", "finite number")


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("[source]\ntype = 'sim'\nstart_pose = { x = inf, y = 0.75 }\n", "source.start_pose.x"),
        ("[source]\ntype = 'sim'\n[source.room]\nsize = [4.55, nan, 2.5]\n",
         "source.room.size.1"),
        ("[source]\ntype = 'sim'\n[[source.sources]]\nposition = [inf, 1.0]\n",
         "source.sources.0.position.0"),
        ("[source]\ntype = 'sim'\nsnr_db = nan\n", "source.snr_db"),
        ("n_sources = 3\n[source]\ntype = 'alsa'\nlatency = inf\n", "source.latency"),
        ("[tdoa.gcc]\nband_hz = [50.0, inf]\n", "tdoa.gcc.band_hz.1"),
        ("[control.adaptive_gain]\nat_zero = inf\n", "control.adaptive_gain.at_zero"),
    ],
)
def test_non_finite_values_nested_in_tables_and_lists_are_refused(
    tmp_path: Path, text: str, where: str
) -> None:
    path = tmp_path / "c.toml"
    path.write_text(text)
    _refused(path, where)


@pytest.mark.parametrize("seconds", ["1e9", "5.5", "60"])
def test_an_audio_timeout_of_more_than_5_s_is_refused(tmp_path: Path, seconds: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text(f"[supervisor]\naudio_timeout_s = {seconds}\n")
    _refused(path, "supervisor.audio_timeout_s", "less than or equal to 5")


def test_an_audio_timeout_shorter_than_two_hops_is_refused(tmp_path: Path) -> None:
    """Two default hops at 16 kHz are 2 x 512 samples = 64 ms."""
    path = tmp_path / "c.toml"
    path.write_text("[supervisor]\naudio_timeout_s = 0.05\n")
    _refused(path, str(path), "supervisor.audio_timeout_s (0.05 s)", "tdoa.gcc.hop (512 samples",
             "16000 Hz", "two hops")
    path.write_text("[supervisor]\naudio_timeout_s = 0.064\n")
    assert load_config(path).supervisor.audio_timeout_s == 0.064
    path.write_text("[supervisor]\naudio_timeout_s = 0.2\n[tdoa.gcc]\nhop = 2048\n")
    _refused(path, "supervisor.audio_timeout_s (0.2 s)", "tdoa.gcc.hop (2048 samples = 128 ms")


def test_the_two_hops_are_those_of_the_scaled_hop(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """At 8 kHz the unset hop scales to 256 samples, still 32 ms: 0.07 s is two hops; a hop
    set to 512 samples is 64 ms there, and 0.07 s is not two of them."""
    path = tmp_path / "c.toml"
    path.write_text("[source]\ntype = 'sim'\nsample_rate = 8000\n"
                    "[supervisor]\naudio_timeout_s = 0.07\n")
    assert load_config(path).tdoa.gcc.hop == 256
    path.write_text(path.read_text() + "[tdoa.gcc]\nhop = 512\n")
    _refused(path, "tdoa.gcc.hop (512 samples = 64 ms at 8000 Hz)")
    monkeypatch.setenv("AURAL_SERVO__SUPERVISOR__AUDIO_TIMEOUT_S", "0.1")
    _refused(path, "environment AURAL_SERVO__SUPERVISOR__AUDIO_TIMEOUT_S")


SIM_SOURCES = "[source]\ntype = 'sim'\n[source.room]\nsize = [4.55, 3.55, 2.5]\n"


@pytest.mark.parametrize(
    ("source", "shown"),
    [
        ("position = [9.0, 2.7]", "sources[1] at (9.0, 2.7) m, height 1.2 m"),
        ("position = [2.0, -0.1]", "sources[1] at (2.0, -0.1) m"),
        ("position = [4.55, 1.0]", "sources[1] at (4.55, 1.0) m"),
        ("position = [2.0, 1.0]\nheight = 3.0", "height 3.0 m"),
    ],
)
def test_a_simulated_source_outside_its_room_is_refused(
    tmp_path: Path, source: str, shown: str
) -> None:
    """It used to load, ``doctor`` said ok, and ``run`` died in pyroomacoustics."""
    path = tmp_path / "c.toml"
    inside = "[[source.sources]]\nposition = [4.232, 2.734]\n"
    path.write_text(SIM_SOURCES + inside + f"[[source.sources]]\n{source}\n" + inside)
    _refused(path, str(path), "source.sources", shown,
             "outside the room (4.55, 3.55, 2.5) m")


def test_the_shipped_simulated_room_with_a_source_outside_is_refused(tmp_path: Path) -> None:
    """The review's repro: a source at (9.0, 2.7) in the 4.55 m room of simulation.toml."""
    path = tmp_path / "sim.toml"
    text = SIMULATION.read_text()
    assert "position = [4.232, 2.734]" in text
    path.write_text(text.replace("position = [4.232, 2.734]", "position = [9.0, 2.7]"))
    _refused(path, "sources[0] at (9.0, 2.7) m", "outside the room (4.55, 3.55, 2.5) m")


@pytest.mark.parametrize(
    "endpoint",
    ["tcp/127.0.0.1:99999", "tcp/127.0.0.1", "tcp/127.0.0.1:", "tcp/:7447", "udp/localhost:0",
     "tcp/127.0.0.1:65536", "tls/[::1]", "tcp/[nonsense]:7447", "tcp/a:b:7447"],
)
def test_impossible_connect_endpoints_are_refused(tmp_path: Path, endpoint: str) -> None:
    path = tmp_path / "c.toml"
    path.write_text(f"[bus]\nconnect = ['{endpoint}']\n")
    message = _refused(path, "bus.connect", "not a Zenoh endpoint", "host:port", "1..65535")
    assert repr(endpoint) in message


def test_impossible_listen_endpoints_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text("[bus]\nmode = 'peer'\nlisten = ['tcp/0.0.0.0:70000']\n")
    _refused(path, "bus.listen", "not a Zenoh endpoint", "0..65535", "'tcp/0.0.0.0:70000'")


@pytest.mark.parametrize(
    "endpoint",
    ["tcp/127.0.0.1:7447", "tcp/localhost:7447", "tls/robot.lan:7447", "tcp/[::1]:7447",
     "tcp/[::]:7447", "tcp/::1:7447", "tls/[::1]:7447#iface=lo",
     "tcp/192.168.1.42:7447#iface=eth0", "udp/127.0.0.1:7447?rel=1", "tcp/[fe80::1%eth0]:7447",
     "tcp/127.0.0.1:65535", "unixsock-stream//tmp/zenoh.sock", "serial//dev/ttyUSB0"],
)
def test_the_endpoint_forms_in_use_stay_valid(endpoint: str) -> None:
    assert BusConfig(connect=(endpoint,), listen=(endpoint,)).connect == (endpoint,)


def test_a_listen_endpoint_may_leave_the_port_to_the_system() -> None:
    """Zenoh listens on a free port for port 0; nothing can connect to port 0."""
    assert BusConfig(listen=("tcp/127.0.0.1:0",)).listen == ("tcp/127.0.0.1:0",)
    with pytest.raises(ValueError, match=r"1\.\.65535"):
        BusConfig(connect=("tcp/127.0.0.1:0",))


def _models() -> list[type]:
    from service.config import IdentificationConfig, MicrophonesConfig
    from service.control.config import AdaptiveGainConfig, ControlConfig
    from service.dsp.config import GccPhatConfig
    from service.home import HomeFile
    from service.pipeline.supervisor import SupervisorConfig
    from service.scene import PoseConfig, SceneConfig
    from service.sources.config import (
        AlsaSourceConfig,
        RoomConfig,
        SimSourceConfig,
        SimSourceSpec,
        WavSourceConfig,
    )
    from service.tracking.config import TrackerConfig

    return [MicrophonesConfig, IdentificationConfig, AdaptiveGainConfig, ControlConfig,
            GccPhatConfig, HomeFile, SupervisorConfig, PoseConfig, SceneConfig, AlsaSourceConfig,
            RoomConfig, SimSourceConfig, SimSourceSpec, WavSourceConfig, TrackerConfig, BusConfig]


def test_every_number_of_the_configuration_states_its_unit() -> None:
    """``source.start_pose.x / y / theta_deg`` had neither description nor unit."""
    missing = [
        f"{model.__name__}.{name}"
        for model in _models()
        for name, field in model.model_fields.items()
        if "float" in str(field.annotation) and "[" not in (field.description or "")
    ]
    assert missing == []
    from service.scene import PoseConfig

    fields = PoseConfig.model_fields
    assert "[m]" in fields["x"].description and "[m]" in fields["y"].description
    assert "[deg]" in fields["theta_deg"].description


def test_every_configuration_model_refuses_non_finite_numbers() -> None:
    from service.config import ServiceConfig
    from service.tracking.config import TdoaConfig

    models = [*_models(), ServiceConfig, TdoaConfig]
    assert [m.__name__ for m in models if m.model_config.get("allow_inf_nan") is not False] == []

"""One settings object from TOML + environment; every mistake names its dotted path."""

from __future__ import annotations

from pathlib import Path

import pytest

from service.config import load_config
from service.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "name", ["simulation", "laptop-usb-mic", "robot-lan", "reverberant-room-48k"]
)
def test_shipped_examples_load(name: str) -> None:
    config = load_config(ROOT / "deploy" / "config" / f"{name}.toml")
    assert config.source_count() == 3


def test_defaults_are_the_simulated_scene_on_loopback() -> None:
    config = load_config()
    assert config.source.type == "sim" and config.source_count() == 3
    assert config.bus.multicast_scouting is False
    assert all("127.0.0.1" in e for e in (config.bus.connect or ()))


def test_environment_overrides_the_file(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "c.toml"
    path.write_text("[control]\ngain = 0.5\n")
    assert load_config(path).control.gain == 0.5
    monkeypatch.setenv("AURAL_SERVO__CONTROL__GAIN", "1.25")
    assert load_config(path).control.gain == 1.25


def test_a_source_override_without_a_source_table(tmp_path: Path, monkeypatch) -> None:
    """The source is a union on ``type``: an override of one of its keys, with no [source] in
    the file, used to fail with "Unable to extract tag"; without the table the source is the
    default (simulated) one, which the override changes. A table without a type is refused:
    a device's settings that forgot it must not drive the robot from a simulated room."""
    path = tmp_path / "c.toml"
    path.write_text("[control]\ngain = 0.5\n")
    monkeypatch.setenv("AURAL_SERVO__SOURCE__BLOCK_SIZE", "1024")
    config = load_config(path)
    assert (config.source.type, config.source.block_size) == ("sim", 1024)
    path.write_text("[source]\nsample_rate = 48000\n")
    with pytest.raises(ConfigError, match=r"c.toml: source: no type given: set source.type to "
                       r"one of 'wav', 'alsa', 'sim'$"):
        load_config(path)


@pytest.mark.parametrize(
    ("text", "variables", "message"),
    [
        # the kind was chosen elsewhere than the faulty value: both are named
        ('[source]\ntype = "wav"\npath = "x.wav"\n', {"AURAL_SERVO__SOURCE__TYPE": "alsa"},
         r"c.toml: source.path: Extra inputs are not permitted \(source.type is alsa, from "
         r"environment AURAL_SERVO__SOURCE__TYPE\)$"),
        ("[control]\ngain = 0.5\n", {"AURAL_SERVO__SOURCE__BLOK": "1"},
         r"environment AURAL_SERVO__SOURCE__BLOK: source.blok: Extra inputs are not permitted "
         r"\(source.type is sim, from the default\)$"),
        # a union inside a union: the path as written, the innermost kind
        ('[source]\ntype = "sim"\n[[source.sources]]\nposition = [1.0, 1.0]\n'
         'signal = { kind = "white", foo = 1 }\n', {},
         r"c.toml: source.sources.0.signal.foo: Extra inputs are not permitted "
         r"\(source.sources.0.signal.kind is white\)"),
        ('[source]\ntype = "sim"\n[[source.sources]]\nposition = [1.0, 1.0]\n'
         "signal = { level_db = -20.0 }\n", {},
         r"c.toml: source.sources.0.signal: no kind given: set source.sources.0.signal.kind "
         r"to one of 'white', 'band', 'speech', 'file' \(source.type is sim\)"),
    ],
)
def test_errors_in_a_union_say_the_path_as_written_and_the_kind(
    tmp_path: Path, monkeypatch, text: str, variables: dict[str, str], message: str
) -> None:
    """pydantic puts the union's tag in the error's path (source.sim.block_size,
    source.sources.0.signal.white.foo): the user wrote neither."""
    path = tmp_path / "c.toml"
    path.write_text(text)
    for name, value in variables.items():
        monkeypatch.setenv(name, value)
    with pytest.raises(ConfigError, match=message) as caught:
        load_config(path)
    assert ".sim." not in str(caught.value) and ".white." not in str(caught.value)


def test_cross_checks_name_the_variable_and_from_home_lets_the_room_play_at_once(
    tmp_path: Path, monkeypatch
) -> None:
    """A cross-section check used to blame the file for a value the environment gave; with
    identification.from_home the simulated sources may all play from the start (no
    succession to identify), which the check refused."""
    path = tmp_path / "c.toml"
    path.write_text('[source]\ntype = "sim"\n')
    monkeypatch.setenv("AURAL_SERVO__SOURCE__IDENTIFICATION_S", "0")
    with pytest.raises(ConfigError, match=r"^environment AURAL_SERVO__SOURCE__IDENTIFICATION_S: "
                       r"source.identification_s \(0.0 s\) differs"):
        load_config(path)
    monkeypatch.setenv("AURAL_SERVO__IDENTIFICATION__FROM_HOME", "true")
    assert load_config(path).source.identification_s == 0
    monkeypatch.setenv("AURAL_SERVO__N_SOURCES", "2")
    with pytest.raises(ConfigError, match=r"^environment AURAL_SERVO__N_SOURCES: n_sources = 2 "
                       "but the simulated room has 3 sources"):
        load_config(path)


def test_a_bad_json_override_names_only_its_variable(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("AURAL_SERVO__BUS__CONNECT", '["tcp/127.0.0.1:17601"]')  # valid
    monkeypatch.setenv("AURAL_SERVO__CONTROL", "{")
    with pytest.raises(ConfigError, match=r"^environment AURAL_SERVO__CONTROL: error parsing"):
        load_config(None)


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("AURAL_SERVO__CONTROLL__GAIN", "0.5", "AURAL_SERVO__CONTROLL__GAIN: no section or "
         "field 'controll'"),
        ("AURAL_SERVO__CONTROL__GAIN", "abc", "environment AURAL_SERVO__CONTROL__GAIN: "
         "control.gain: Input should be a valid number"),
        ("AURAL_SERVO__TDOA__GCC__BAND_HZ", "[50,4000", "environment "
         "AURAL_SERVO__TDOA__GCC__BAND_HZ: error parsing value"),
        ("AURAL_SERVO__CONTROL", "{", "environment AURAL_SERVO__CONTROL: error parsing"),
        # inside the source's union: the variable, and the path as written (no "sim" tag)
        ("AURAL_SERVO__SOURCE__BLOCK_SIZE", "abc", "environment "
         "AURAL_SERVO__SOURCE__BLOCK_SIZE: source.block_size: Input should be a valid integer"
         ".* \\(source.type is sim, from the default\\)$"),
        ("AURAL_SERVO__SOURCE__BLOK", "3", "environment AURAL_SERVO__SOURCE__BLOK: "
         "source.blok: Extra inputs are not permitted"),
    ],
)
def test_environment_mistakes_name_the_variable(tmp_path: Path, monkeypatch, name: str,
                                                value: str, message: str) -> None:
    """A mistyped section would be ignored and a malformed value would raise pydantic's own
    error; a wrong value would be blamed on the file."""
    path = tmp_path / "c.toml"
    path.write_text("[control]\ngain = 0.5\n")
    monkeypatch.setenv(name, value)
    with pytest.raises(ConfigError, match=message.replace("[", r"\[")) as caught:
        load_config(path)
    assert "\n" not in str(caught.value) and str(path) not in str(caught.value)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[control]\ngainn = 1\n", "control.gainn: Extra inputs"),
        ("[tdoa.gcc]\nhop = 'fast'\n", "tdoa.gcc.hop"),
        ("[microphones]\nspacing_m = -0.2\n", "microphones.spacing_m"),
        (
            "[tdoa.gcc]\nframe_length = 64\nhop = 32\n[microphones]\nspacing_m = 1.0\n",
            "shorter than twice the largest delay",
        ),
        ("[source]\ntype = 'sim'\nmic_spacing = 0.3\n", "differs from microphones.spacing_m"),
        ("[source]\ntype = 'sim'\nidentification_gap_s = 0.5\n",
         "differs from identification.gap_s"),
        ("[identification]\nseconds_per_source = 2.0\ngap_s = 1.0\n", "gap_s must be shorter"),
        ("[source]\ntype = 'sim'\nidentification_s = 1.0\nidentification_gap_s = 0.5\n",
         "shorter than half of identification_s"),
        ("[source]\ntype = 'alsa'\n", "n_sources"),
        ("[source]\ntype = 'tape'\n", "source"),
        ("control = 3\n", "control"),
        ("not toml at all [", "not valid TOML"),
    ],
)
def test_mistakes_name_their_path(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        load_config(path)
    assert str(path) in str(info.value)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such configuration file"):
        load_config(tmp_path / "absent.toml")


def test_gcc_defaults_follow_the_source_rate(tmp_path: Path) -> None:
    """At 48 kHz the unset window, hop and band keep their 16 kHz durations and reach Nyquist;
    what the file sets is kept (a set window keeps the default hop)."""
    alsa = '[source]\ntype = "alsa"\nsample_rate = 48000\nblock_size = 960\n'
    path = tmp_path / "c.toml"
    path.write_text("n_sources = 3\n" + alsa)
    gcc = load_config(path).tdoa.gcc
    assert (gcc.frame_length, gcc.hop, gcc.band_hz) == (6144, 1536, (50.0, 24000.0))
    path.write_text("n_sources = 3\n" + alsa + "[tdoa.gcc]\nframe_length = 4096\n")
    gcc = load_config(path).tdoa.gcc
    assert (gcc.frame_length, gcc.hop, gcc.band_hz) == (4096, 512, (50.0, 24000.0))
    path.write_text("n_sources = 3\n" + alsa.replace("48000", "16000"))
    assert load_config(path).tdoa.gcc == load_config().tdoa.gcc


@pytest.mark.parametrize("gcc", ["", "[tdoa.gcc]\nframe_length = 4096\nhop = 1024\n"])
def test_a_config_built_in_python_scales_the_gcc_as_one_read_from_a_file(
    tmp_path: Path, gcc: str
) -> None:
    """The GCC defaults are for 16 kHz; at 48 kHz the window, hop and band a configuration did
    not give follow the rate whether it was read from TOML or built in Python."""
    from service.config import ServiceConfig
    from service.dsp import GccPhatConfig
    from service.sources import SimSourceConfig
    from service.tracking import TdoaConfig

    path = tmp_path / "c.toml"
    path.write_text('[source]\ntype = "sim"\nsample_rate = 48000\n' + gcc)
    given = {"frame_length": 4096, "hop": 1024} if gcc else {}
    built = ServiceConfig(source=SimSourceConfig(sample_rate=48000),
                          tdoa=TdoaConfig(gcc=GccPhatConfig(**given)))
    assert built.tdoa.gcc == load_config(path).tdoa.gcc
    window = (4096, 1024) if gcc else (6144, 1536)  # given, or 128 ms / 32 ms at 48 kHz
    assert (built.tdoa.gcc.frame_length, built.tdoa.gcc.hop) == window
    assert built.tdoa.gcc.band_hz[1] == 24000.0

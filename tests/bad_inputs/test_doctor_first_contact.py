"""What ``doctor`` tells a newcomer: the ``AURAL_SERVO__*`` overrides in effect and the
look-alikes that set nothing, every capture device on its own line, and what to start when no
router answers. A real ``python -m service doctor`` with a real ALSA configuration (the
``file`` PCM plugin under a temporary HOME) and a client whose router is not up."""

from __future__ import annotations

import ctypes.util
import socket
from pathlib import Path

import pytest

from service.cli.cmd_doctor import check_environment
from tests.helpers.bad_inputs import cli_subprocess, finish

DEVICES = [f"mic{i:02d}" for i in range(1, 13)]  # more than any summary would show


def test_environment_lists_overrides_and_names_each_look_alike() -> None:
    ok, detail = check_environment({
        "AURAL_SERVO__CONTROL__GAIN": "0.5",
        "AURAL_SERVO_SOURCE__TYPE": "wav",  # one underscore: pydantic-settings ignores it
        "AURAL_SERVO__SOURCE__BLOKC_SIZE": "512",  # no such key
        "aural_servo__supervisor__audio_timeout_s": "0.4",  # read, but not as documented
        "PATH": "/usr/bin",
    })
    assert not ok
    lines = detail.split("\n")
    assert lines[0] == "2 AURAL_SERVO__* override(s) in effect, 2 variable(s) that set nothing"
    assert "AURAL_SERVO__CONTROL__GAIN='0.5' sets control.gain" in lines
    assert "aural_servo__supervisor__audio_timeout_s='0.4' sets supervisor.audio_timeout_s" in lines
    assert any(line.startswith("AURAL_SERVO_SOURCE__TYPE is ignored") for line in lines)
    unknown = "AURAL_SERVO__SOURCE__BLOKC_SIZE: the configuration has no key source.blokc_size"
    assert unknown in lines
    assert any("spell it AURAL_SERVO__SUPERVISOR__AUDIO_TIMEOUT_S" in line for line in lines)
    assert not any("PATH" in line for line in lines)


def test_environment_with_only_good_overrides_is_ok() -> None:
    # a key of one member of the source union only (the wav path), and no override at all
    assert check_environment({"AURAL_SERVO__SOURCE__PATH": "a.wav"})[0]
    assert check_environment({}) == (True, "0 AURAL_SERVO__* override(s) in effect")


@pytest.mark.alsa
@pytest.mark.zenoh
@pytest.mark.skipif(
    ctypes.util.find_library("portaudio") is None, reason="libportaudio2 is not installed"
)
def test_doctor_lists_every_device_the_overrides_and_what_to_start(tmp_path: Path) -> None:
    home = tmp_path / "home"
    home.mkdir()
    (home / "silence.raw").write_bytes(bytes(4 * 16000))
    (home / ".asoundrc").write_text("".join(
        f'pcm.{name} {{ type file slave {{ pcm "null" }} file "/dev/null" '
        f'infile "{home / "silence.raw"}" format "raw" }}\n'
        for name in DEVICES
    ))
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]  # nobody listens there
    config = tmp_path / "client.toml"
    config.write_text(f'[bus]\nmode = "client"\nconnect = ["tcp/127.0.0.1:{port}"]\n')
    result = finish(cli_subprocess(
        "doctor", "--config", str(config),
        env={"HOME": str(home), "AURAL_SERVO_CONTROL__GAIN": "0.5"},
    ), 90.0)
    assert result.returncode == 1 and "Traceback" not in result.stderr, result
    out = result.stdout
    assert "FAIL environment: 0 AURAL_SERVO__* override(s) in effect" in out, out
    assert "AURAL_SERVO_CONTROL__GAIN is ignored" in out
    for name in DEVICES:
        assert f"] {name} (ALSA, " in out, (name, out)
    zenoh = out[out.index("FAIL zenoh: "):]
    assert f"start a router, 'aural-servo router --listen tcp/127.0.0.1:{port}'" in zenoh, zenoh


@pytest.mark.parametrize("content", [None, "{ not json5 ["], ids=["missing", "invalid"])
def test_a_bad_zenoh_file_is_one_fail_line(tmp_path: Path, content: str | None) -> None:
    zenoh_file = tmp_path / "zenoh.json5"
    if content is not None:
        zenoh_file.write_text(content)
    proc = cli_subprocess("doctor", env={"AURAL_SERVO__BUS__ZENOH_CONFIG_FILE": str(zenoh_file)})
    result = finish(proc)
    assert result.returncode == 1, result
    assert "Traceback" not in result.stderr, result.stderr
    fails = [line for line in result.stdout.splitlines() if line.startswith("FAIL zenoh:")]
    assert len(fails) == 1 and str(zenoh_file) in fails[0], result.stdout

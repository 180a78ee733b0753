"""The corpus again through real ``python -m service`` processes, one case per command, started
together (each new interpreter costs ~2.5 s of CPU in imports): what a user or systemd sees.
The missing-device cases need a fresh PortAudio reading an empty HOME (no capture device)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.helpers.bad_inputs import (
    CliResult,
    assert_one_line_error,
    cli_subprocess,
    finish,
    noise,
    wav_run_config,
    write_home,
    write_pcm16,
)

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, CliResult]:
    folder = tmp_path_factory.mktemp("subprocess")
    empty_home = folder / "empty_home"
    empty_home.mkdir()
    wav = write_pcm16(folder / "noise.wav", noise(1.0))
    home = write_home(folder / "home.json")
    corrupt = folder / "corrupt.wav"
    corrupt.write_bytes(b"RIFF\x10\x00\x00\x00WAVEfmt garbage" + bytes(100))
    unknown = wav_run_config(folder / "unknown.toml", wav, "[colour]\nname = 'red'\n")
    alsa = folder / "alsa.toml"
    alsa.write_text(
        "n_sources = 3\n[source]\ntype = 'alsa'\ndevice = 'nosuchmic'\n"
        "[bus]\nmode = 'peer'\nlisten = []\nconnect = []\n"
    )
    other_version = write_home(folder / "v2.json", version=2)
    silent = write_pcm16(folder / "silent.wav", np.zeros((4 * 16000, 2), np.float32))
    silent_run = wav_run_config(
        folder / "silent.toml", silent, "[identification]\nseconds_per_source = 1.0\n"
    )
    no_device = {"HOME": str(empty_home)}
    started = {
        "replay corrupt header": cli_subprocess("replay", str(corrupt), "--home", str(home)),
        "run unknown key": cli_subprocess("run", "--config", str(unknown), "--home", str(home)),
        "run missing device": cli_subprocess(
            "run", "--config", str(alsa), "--home", str(home), env=no_device
        ),
        "teach missing device": cli_subprocess(
            "teach", "--config", str(alsa), "--out", str(folder / "out.json"), env=no_device
        ),
        "run home of another version": cli_subprocess(
            "run",
            "--config",
            str(wav_run_config(folder / "ok.toml", wav)),
            "--home",
            str(other_version),
        ),
        "doctor bad config": cli_subprocess("doctor", "--config", str(unknown)),
        "run on silence": cli_subprocess(
            "run", "--config", str(silent_run), "--home", str(home), "--plain-logs"
        ),
    }
    return {name: finish(proc) for name, proc in started.items()}


def test_replay_corrupt_header(results: dict[str, CliResult]) -> None:
    result = results["replay corrupt header"]
    assert result.returncode == 2
    assert_one_line_error(result, "replay", "corrupt.wav", "corrupt")


def test_run_unknown_key(results: dict[str, CliResult]) -> None:
    result = results["run unknown key"]
    assert result.returncode == 2
    assert_one_line_error(result, "run", "colour", "extra inputs")


@pytest.mark.parametrize("command", ["run", "teach"])
def test_missing_capture_device(results: dict[str, CliResult], command: str) -> None:
    result = results[f"{command} missing device"]
    assert result.returncode == 2
    assert_one_line_error(result, command, "'nosuchmic'")


def test_run_home_of_another_version(results: dict[str, CliResult]) -> None:
    result = results["run home of another version"]
    assert result.returncode == 2
    assert_one_line_error(result, "run", "version 2", "teach the home again")


def test_doctor_bad_config(results: dict[str, CliResult]) -> None:
    result = results["doctor bad config"]
    assert result.returncode == 1 and "Traceback" not in result.stderr, result
    assert any(line.startswith("FAIL config:") for line in result.stdout.splitlines())


def test_run_on_silence_holds_and_says_why(results: dict[str, CliResult]) -> None:
    """The daemon cannot identify silent sources: it holds (zero twists) with the reason until
    the file ends, logs it, and its last line says why and what to fix; exit 1 (a run-time
    fault, not a usage error)."""
    result = results["run on silence"]
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr
    assert "identification refused" in result.stderr
    last = result.stderr.strip().splitlines()[-1]
    assert last == (
        "aural-servo run: error: identification: source S1: no usable hop during its "
        "identification; holding: fix the configuration (identification, microphones, home) "
        "and restart"
    ), last

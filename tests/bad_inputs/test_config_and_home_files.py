"""Bad configurations, home files and options given to ``run``, ``teach``, ``replay`` and
``doctor``: one clear line on stderr naming the problem, a non-zero exit, no traceback."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from bad_input_helpers import (
    assert_one_line_error,
    cli_inprocess,
    noise,
    wav_run_config,
    write_home,
    write_pcm16,
)


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("inputs")


@pytest.fixture(scope="module")
def wav(folder: Path) -> Path:
    return write_pcm16(folder / "noise.wav", noise(1.0))


@pytest.fixture(scope="module")
def home(folder: Path) -> Path:
    return write_home(folder / "home.json")


def run(config: Path, home: Path):
    return cli_inprocess("run", "--config", str(config), "--home", str(home))


CONFIG_CASES = {
    # name: (TOML appended after the [bus] table, fragments of the one line)
    "unknown top-level key": ("[colour]\nname = 'red'\n", ("colour", "extra inputs")),
    "unknown nested key": (
        "[supervisor]\nmin_confidense = 0.3\n",
        ("supervisor.min_confidense", "extra inputs"),
    ),
    "unknown key in the source": ("", ("source.gain", "extra inputs")),
    "wrong type": ("[microphones]\nspacing_m = 'wide'\n", ("microphones.spacing_m", "number")),
    "wrong type, table for a number": ("[control]\ngain = { value = 1 }\n", ("control",)),
    "negative spacing": (
        "[microphones]\nspacing_m = -0.2\n",
        ("microphones.spacing_m", "greater than 0"),
    ),
    "zero sample rate": ("", ("source.sample_rate", "greater than 0")),
    "window shorter than the largest delay": (
        "[microphones]\nspacing_m = 5.0\n[tdoa.gcc]\nframe_length = 256\nhop = 128\n",
        ("tdoa.gcc.frame_length", "shorter than twice the largest delay"),
    ),
    "publish rate out of range": (
        "[supervisor]\npublish_rate_hz = 1e6\n",
        ("supervisor.publish_rate_hz",),
    ),
    "endpoint off the bus grammar": ("", ("bus.connect", "not a zenoh endpoint")),
}


@pytest.mark.parametrize("case", list(CONFIG_CASES), ids=list(CONFIG_CASES))
def test_bad_config_for_run(case: str, folder: Path, wav: Path, home: Path) -> None:
    extra, fragments = CONFIG_CASES[case]
    path = wav_run_config(folder / f"{case.replace(' ', '_')}.toml", wav, extra)
    text = path.read_text()
    if case == "unknown key in the source":
        text = text.replace('type = "wav"\n', 'type = "wav"\ngain = 2.0\n')
    if case == "zero sample rate":
        text = text.replace('type = "wav"\n', 'type = "wav"\nsample_rate = 0\n')
    if case == "endpoint off the bus grammar":
        text = text.replace("connect = []", 'connect = ["127.0.0.1:7447"]')
    path.write_text(text)
    assert_one_line_error(run(path, home), "run", str(path), *fragments)


def test_malformed_toml(folder: Path, home: Path) -> None:
    path = folder / "broken.toml"
    path.write_text("[source\ntype = 'wav'\n")
    assert_one_line_error(run(path, home), "run", "not valid toml")


def test_missing_config_file(folder: Path, home: Path) -> None:
    assert_one_line_error(run(folder / "absent.toml", home), "run", "no such configuration file")


def test_config_is_a_directory(folder: Path, home: Path) -> None:
    assert_one_line_error(run(folder, home), "run", "is a directory")


def test_bad_environment_override(
    folder: Path, wav: Path, home: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("AURAL_SERVO__MICROPHONES__SPACING_M", "twenty centimetres")
    path = wav_run_config(folder / "fine.toml", wav)
    assert_one_line_error(run(path, home), "run", "microphones.spacing_m")


@pytest.mark.parametrize("kind", ["wav", "sim"])
def test_run_refuses_a_source_that_is_not_paced(kind: str, folder: Path, wav: Path,
                                                 home: Path) -> None:
    # read as fast as possible, the runner's queue dropped most of the audio (370 of 437
    # blocks) and the run ended on a misleading identification error
    source = f'type = "wav"\npath = "{wav}"' if kind == "wav" else 'type = "sim"'
    path = folder / f"unpaced_{kind}.toml"
    path.write_text(f"n_sources = 3\n[source]\n{source}\nrealtime = false\n")
    line = assert_one_line_error(run(path, home), "run", "source.realtime is false")
    assert "aural-servo replay" in line


def test_run_refuses_blocks_longer_than_half_the_audio_timeout(folder: Path, wav: Path,
                                                             home: Path) -> None:
    """A 256 ms block brings its eight hops at once; with the 0.2 s timeout the last one goes
    stale before the next block, and the twist would drop to zero between blocks
    (tests/pipeline/test_daemon_logs.py shows the hold between such bursts)."""
    from service.cli.cmd_run import check_block_spacing
    from service.config import load_config

    # a peer that connects nowhere: without the check, run would play the file and fail
    # otherwise, not wait for a router
    path = wav_run_config(folder / "long_blocks.toml", wav)
    path.write_text(path.read_text().replace("realtime = true\n", "realtime = true\n"
                                             "block_size = 4096\n"))
    assert_one_line_error(run(path, home), "run",
                          f"{path}: supervisor.audio_timeout_s (0.2 s) is shorter than two "
                          "blocks of source.block_size (4096 frames = 256 ms at 16000 Hz)")
    doctor = cli_inprocess("doctor", "--config", str(path))
    assert doctor.returncode == 1 and "FAIL source: " in doctor.stdout
    assert "two blocks" in doctor.stdout
    path.write_text(path.read_text() + "[supervisor]\naudio_timeout_s = 0.6\n")
    check_block_spacing(load_config(path), str(path))  # long enough for two blocks: accepted


def test_n_sources_differs_from_the_simulated_room(folder: Path, home: Path) -> None:
    path = folder / "sim.toml"
    path.write_text("n_sources = 2\n[source]\ntype = 'sim'\n")
    assert_one_line_error(
        cli_inprocess("teach", "--config", str(path), "--out", str(folder / "h.json")),
        "teach",
        "n_sources = 2 but the simulated room has 3 sources",
    )


def test_teach_into_a_missing_folder(folder: Path) -> None:
    path = folder / "sim_ok.toml"
    path.write_text("[source]\ntype = 'sim'\n")
    out = folder / "no" / "such" / "home.json"
    result = cli_inprocess("teach", "--config", str(path), "--out", str(out))
    assert_one_line_error(result, "teach", "no such folder")


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (("--identify-seconds", "-1"), "--identify-seconds must be positive"),
        (("--identify-seconds", "nan"), "--identify-seconds must be positive"),
        (("--identify-seconds", "soon"), "invalid float value"),
    ],
)
def test_bad_replay_options(wav: Path, home: Path, args: tuple[str, ...], fragment: str) -> None:
    result = cli_inprocess("replay", str(wav), "--home", str(home), *args)
    assert_one_line_error(result, "replay", fragment)


def test_replay_of_silence_cannot_identify(folder: Path, home: Path) -> None:
    silent = write_pcm16(folder / "silent.wav", np.zeros((4 * 16000, 2), np.float32))
    result = cli_inprocess(
        "replay",
        str(silent),
        "--home",
        str(home),
        "--identify-seconds",
        "1",
        "--out",
        str(folder / "silent.jsonl"),
    )
    assert_one_line_error(result, "replay", "source S1: no usable hop during its identification")


HOME_CASES = {
    # name: (fields replaced in a valid home file, fragments of the one line)
    "another version": ({"version": 2}, ("version 2", "teach the home again")),
    "no version": ({"version": None}, ("version none",)),
    "another number of sources": (
        {"tau_star_s": [1e-4, 2e-4], "tau_spread_s": [1e-6, 1e-6]},
        ("home_2.json: has 2 sources, the configuration 3",),
    ),
    "another spacing": ({"spacing_m": 0.3}, ("spacing 0.3 m", "0.2 m")),
    "another sample rate": ({"sample_rate": 48000}, ("48000 hz", "16000 hz")),
    "another speed of sound": ({"speed_of_sound": 300.0}, ("speed of sound 300", "343")),
    "non-finite tau": ({"tau_star_s": [float("nan"), 1e-4, 2e-4]}, ("finite",)),
    "tau beyond d / c": ({"tau_star_s": [9e-4, 1e-4, 2e-4]}, ("exceeds d / c",)),
    "lengths differ": ({"tau_spread_s": [1e-6]}, ("differ in length",)),
    "unknown field": ({"colour": "red"}, ("colour", "extra inputs")),
}


@pytest.mark.parametrize("case", list(HOME_CASES), ids=list(HOME_CASES))
def test_bad_home_for_run(case: str, folder: Path, wav: Path) -> None:
    update, fragments = HOME_CASES[case]
    home = write_home(folder / f"home_{list(HOME_CASES).index(case)}.json", **update)
    config = wav_run_config(folder / "ok.toml", wav)
    assert_one_line_error(run(config, home), "run", *fragments)


def test_home_not_json(folder: Path, wav: Path) -> None:
    home = folder / "garbage.json"
    home.write_bytes(b"\x00\xff{not json")
    config = wav_run_config(folder / "ok.toml", wav)
    assert_one_line_error(run(config, home), "run", "not a readable json home file")


def test_home_missing(folder: Path, wav: Path) -> None:
    config = wav_run_config(folder / "ok.toml", wav)
    line = assert_one_line_error(run(config, folder / "nohome.json"), "run", "no such home file")
    assert "aural-servo teach" in line


def test_doctor_reports_a_bad_config_and_a_bad_home(folder: Path, wav: Path) -> None:
    """doctor prints one line per check; the failing ones start with FAIL; exit 1."""
    config = wav_run_config(folder / "doctor.toml", wav, "[colour]\nname = 'red'\n")
    home = write_home(folder / "doctor_home.json", version=3)
    result = cli_inprocess("doctor", "--config", str(config), "--home", str(home))
    assert result.returncode == 1 and "Traceback" not in result.stderr
    lines = result.stdout.splitlines()
    assert any(line.startswith("FAIL config:") and "colour" in line for line in lines), lines
    assert any(line.startswith("FAIL home:") and "version 3" in line for line in lines), lines


def test_doctor_builds_the_tracker_and_says_which_fft_it_uses(
    folder: Path, wav: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The settings that depend on what is installed are judged by building the tracker: an
    FFT lag curve asked for where pyFFTW does not import is a FAIL line naming the fix."""
    from service.dsp import fft as fft_module

    config = wav_run_config(folder / "doctor_fft.toml", wav, '[tdoa.gcc]\nlag_curve = "fft"\n')
    result = cli_inprocess("doctor", "--config", str(config))
    lines = [line for line in result.stdout.splitlines() if "tracker: " in line]
    assert len(lines) == 1, result.stdout
    if fft_module.fftw_installed():
        assert lines[0].startswith("ok") and "lag curve by one inverse FFT" in lines[0], lines
    monkeypatch.setattr(fft_module, "_fftw_import_error", lambda: "No module named 'pyfftw'")
    result = cli_inprocess("doctor", "--config", str(config))
    assert result.returncode == 1 and "Traceback" not in result.stderr
    lines = [line for line in result.stdout.splitlines() if "tracker: " in line]
    assert len(lines) == 1 and lines[0].startswith("FAIL tracker:"), result.stdout
    assert "pip install 'aural-servo[fftw]'" in lines[0], lines[0]

"""Replay and ``tdoa`` analyse a recording at its own rate with the window the daemon uses.

The GCC defaults (2048 / 512 samples, 50-8000 Hz) are 16 kHz values; ``load_config`` scales
the ones a file leaves unset to the source's rate. Commands that set the rate themselves (the
replay takes the home's, ``tdoa`` the file's) must scale them too.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from service.config import ServiceConfig
from service.home import save_home
from service.replay import replay_config
from tests.helpers.cli import aural
from tests.helpers.recordings import SCENE_HOME

HOME_48K = SCENE_HOME.model_copy(update={"sample_rate": 48000})


def noise_wav(path: Path, rate: int, seconds: float) -> Path:
    rng = np.random.default_rng(0)
    sf.write(path, rng.normal(0, 0.1, (int(rate * seconds), 2)).astype(np.float32), rate,
             subtype="FLOAT")
    return path


def test_replay_at_48k_uses_the_48k_window_hop_and_band(tmp_path: Path) -> None:
    config = replay_config(ServiceConfig(n_sources=3), tmp_path / "r.wav", HOME_48K, None)
    gcc = config.tdoa.gcc
    assert config.source.sample_rate == 48000
    assert (gcc.frame_length, gcc.hop, gcc.band_hz[1]) == (6144, 1536, 24000.0)
    at_16k = replay_config(ServiceConfig(n_sources=3), tmp_path / "r.wav", SCENE_HOME, None)
    assert (at_16k.tdoa.gcc.frame_length, at_16k.tdoa.gcc.hop) == (2048, 512)


def test_replay_refuses_a_home_taught_at_another_rate_than_the_given_config(
    tmp_path: Path,
) -> None:
    home = tmp_path / "home48.json"
    save_home(HOME_48K, home)
    config = tmp_path / "c16.toml"
    config.write_text("n_sources = 3\n[source]\ntype = 'wav'\npath = 'x.wav'\n")
    wav = noise_wav(tmp_path / "r.wav", 48000, 0.5)
    result = aural("replay", str(wav), "--home", str(home), "--config", str(config))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "taught at 48000 Hz" in result.stderr and "16000 Hz" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_tdoa_at_48k_hops_every_32_ms_after_a_128_ms_window(tmp_path: Path) -> None:
    wav = noise_wav(tmp_path / "n48.wav", 48000, 0.5)
    result = aural("tdoa", str(wav), "--sources", "1", "--spacing", "0.2", "--json")
    assert result.returncode == 0, result.stderr
    times = [json.loads(line)["t"] for line in result.stdout.splitlines()[:3]]
    assert times == pytest.approx([0.128, 0.160, 0.192], abs=1e-4)


def test_a_reader_that_goes_away_ends_the_command_quietly(tmp_path: Path) -> None:
    """``aural-servo tdoa ... | head -1``: no BrokenPipeError traceback, the shell's 141."""
    wav = noise_wav(tmp_path / "n16.wav", 16000, 20.0)
    command = [sys.executable, "-m", "service", "tdoa", str(wav), "--sources", "1",
               "--spacing", "0.2", "--json"]
    with subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE) as process:
        assert process.stdout is not None and process.stderr is not None
        process.stdout.readline()
        process.stdout.close()  # as `head -1` does after its line
        stderr = process.stderr.read().decode()
        code = process.wait(timeout=120)
    assert code == 141 and "Traceback" not in stderr, stderr


def test_replay_names_the_home_file_when_its_identities_are_missing(tmp_path: Path) -> None:
    """``identification.from_home`` needs the identities stored in the home file; the error
    must say which file (the pipeline itself has no path to give)."""
    home = tmp_path / "plain_home.json"
    save_home(SCENE_HOME, home)  # a valid home with no identity data
    config = tmp_path / "from_home.toml"
    config.write_text("n_sources = 3\n[source]\ntype = 'wav'\npath = 'x.wav'\n"
                      "[identification]\nfrom_home = true\n")
    wav = noise_wav(tmp_path / "r.wav", 16000, 0.5)
    result = aural("replay", str(wav), "--home", str(home), "--config", str(config))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert f"{home}: identification.from_home is set" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1

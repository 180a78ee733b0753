"""Teach a home and replay recordings rendered in the room at known poses (CLI, as a user)."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from service.geometry import FieldModel, MicPair, ideal_tau
from service.home import load_home
from service.messages import Pose2D
from service.scene import DEFAULT_SCENE
from tests.helpers.cli import aural
from tests.helpers.recordings import IDENTIFY_S, render, room_config, write_wav

SOURCES = DEFAULT_SCENE.source_array()
HOME = DEFAULT_SCENE.home.to_pose()
MICS = MicPair(0.2)


def write_config(path: Path, pose: Pose2D, extra: str = "") -> Path:
    path.write_text(
        "[source]\n"
        'type = "sim"\n'
        "identification_s = 1.0\n"
        "block_size = 512\n"
        f"start_pose = {{ x = {pose.x}, y = {pose.y}, theta_deg = {math.degrees(pose.theta)} }}\n"
        "[source.room]\nabsorption = 0.9\n"
        "[identification]\nseconds_per_source = 1.0\n" + extra
    )
    return path


@pytest.fixture(scope="module")
def home_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("home")
    config = write_config(folder / "teach.toml", HOME)
    out = folder / "home.json"
    result = aural("teach", "--config", str(config), "--out", str(out), "--seconds", "3")
    assert result.returncode == 0, result.stderr
    return out


def test_taught_home_matches_the_geometry(home_file: Path) -> None:
    home = load_home(home_file)
    truth = ideal_tau(HOME, SOURCES, MICS, FieldModel.NEAR)
    assert home.n_sources == 3 and home.sample_rate == 16000
    np.testing.assert_allclose(home.tau_star(), truth, atol=10e-6)
    assert max(home.tau_spread_s) < 5e-6
    assert home.identity  # signatures kept for identification.from_home


def test_replay_gives_tau_per_hop_matching_the_known_poses(home_file: Path, tmp_path: Path) -> None:
    first = DEFAULT_SCENE.start.to_pose()
    second = Pose2D(2.6, 1.2, math.radians(5.0))
    switch = 3 * IDENTIFY_S + 3.0
    samples = render(room_config(first), [(switch, second)], switch + 3.0)
    wav = write_wav(tmp_path / "recording.wav", samples)
    log = tmp_path / "log.jsonl"
    result = aural(
        "replay", str(wav), "--home", str(home_file), "--out", str(log), "--identify-seconds", "1"
    )
    assert result.returncode == 0, result.stderr
    assert "x real time" in result.stderr and "of set-up" in result.stderr
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert {"t", "tau_s", "confidence", "state", "twist"} <= set(records[0])
    for pose, start, stop in ((first, 3.5, switch), (second, switch + 0.6, switch + 2.9)):
        truth = ideal_tau(pose, SOURCES, MICS, FieldModel.NEAR)
        window = [r for r in records if start <= r["t"] <= stop]
        assert len(window) > 10
        taus = np.array([r["tau_s"] for r in window], dtype=float)
        errors = np.abs(taus - truth)
        # the tracker's criterion: within one sample (62.5 us) of the direct path
        assert np.median(errors) < 25e-6, errors.max(axis=0)
        assert np.mean(errors < 62.5e-6) > 0.95
    twists = np.array([r["twist"] for r in records])
    assert np.all(np.isfinite(twists))


def test_teach_refuses_when_too_few_sources_are_tracked(tmp_path: Path) -> None:
    config = write_config(
        tmp_path / "silent.toml",
        HOME,
        "[[source.sources]]\nposition = [4.232, 2.734]\n"
        "[[source.sources]]\nposition = [2.969, 3.244]\n"
        "[[source.sources]]\nposition = [1.869, 3.326]\noff_intervals = [[0.0, 100.0]]\n",
    )
    result = aural(
        "teach", "--config", str(config), "--out", str(tmp_path / "h.json"), "--seconds", "2"
    )
    assert result.returncode == 2
    assert "tracked reliably" in result.stderr and result.stderr.count("\n") == 1


@pytest.mark.parametrize(("model", "message"), [
    ("holonomic", '2 sources cannot home the base\'s 3 DOF, one source controlling one DOF: add '
                  'sources, or microphones.base_model = "unicycle" (2 DOF)'),
    ("unicycle", None),
])
def test_teach_with_fewer_sources_than_the_dof_says_so(tmp_path: Path, model: str,
                                                      message: str | None) -> None:
    """It used to teach for seconds and then say "only 2 of 2 sources were tracked reliably
    (sources [] were not)", blaming the tracking; it now says so before teaching."""
    config = write_config(
        tmp_path / "two.toml",
        HOME,
        "[[source.sources]]\nposition = [4.232, 2.734]\n"
        "[[source.sources]]\nposition = [2.969, 3.244]\n"
        f'[microphones]\nbase_model = "{model}"\n',
    )
    started = time.monotonic()
    result = aural(
        "teach", "--config", str(config), "--out", str(tmp_path / "h.json"), "--seconds", "2"
    )
    if message is None:
        assert result.returncode == 0, result.stderr
        return
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
    assert message in result.stderr
    assert time.monotonic() - started < 30  # refused before the room's seconds of teaching


def test_replay_errors_are_one_line(home_file: Path, tmp_path: Path) -> None:
    missing = aural("replay", str(tmp_path / "nope.wav"), "--home", str(home_file))
    assert missing.returncode == 2 and "nope.wav" in missing.stderr
    mono = tmp_path / "mono.wav"
    sf.write(mono, np.zeros(16000, dtype=np.float32), 16000)
    one_channel = aural("replay", str(mono), "--home", str(home_file))
    assert one_channel.returncode == 2 and one_channel.stderr.count("\n") == 1
    bad_home = aural("replay", str(mono), "--home", str(tmp_path / "none.json"))
    assert bad_home.returncode == 2 and "no such home file" in bad_home.stderr
    gap = write_config(tmp_path / "gap.toml", HOME, "gap_s = 0.3\n")
    gap.write_text(gap.read_text().replace("block_size", "identification_gap_s = 0.3\nblock_size"))
    short = aural("replay", str(mono), "--home", str(home_file), "--config", str(gap),
                  "--identify-seconds", "0.5")
    assert short.returncode == 2 and short.stderr.count("\n") == 1
    assert "identification.gap_s" in short.stderr


def test_teach_holds_the_simulated_microphones_at_the_given_home(tmp_path: Path) -> None:
    config = write_config(tmp_path / "start.toml", DEFAULT_SCENE.start.to_pose())
    out = tmp_path / "home.json"
    result = aural(
        "teach",
        "--config",
        str(config),
        "--out",
        str(out),
        "--seconds",
        "2",
        "--sim-home",
        "3.1",
        "1.75",
        "10",
    )
    assert result.returncode == 0, result.stderr
    truth = ideal_tau(HOME, SOURCES, MICS, FieldModel.NEAR)
    np.testing.assert_allclose(load_home(out).tau_star(), truth, atol=10e-6)

"""Band-coded sources through teach and replay: no identification phase, identity by band."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from service.config import load_config
from service.geometry import FieldModel, MicPair, ideal_tau
from service.home import load_home
from service.messages import Pose2D
from service.scene import DEFAULT_SCENE
from tests.helpers.cli import aural
from tests.helpers.recordings import render, write_wav

SOURCES = DEFAULT_SCENE.source_array()
HOME = DEFAULT_SCENE.home.to_pose()
MICS = MicPair(0.2)
BANDS = ((300.0, 2400.0), (2800.0, 4800.0), (5300.0, 7600.0))  # one per source [Hz]


def band_config(path: Path, pose: Pose2D, silent: int | None = None, extra: str = "") -> Path:
    """Three band-noise sources, each in its own band, all playing from the first sample
    (``silent``: that one never plays)."""
    sources = "".join(
        f"[[source.sources]]\nposition = [{x}, {y}]\n"
        f'signal = {{ kind = "band", low_hz = {lo}, high_hz = {hi}, seed_offset = {i} }}\n'
        + ("off_intervals = [[0.0, 100.0]]\n" if i == silent else "")
        for i, ((x, y), (lo, hi)) in enumerate(zip(SOURCES.tolist(), BANDS, strict=True))
    )
    bands = ", ".join(f"[{lo}, {hi}]" for lo, hi in BANDS)
    path.write_text(
        "[source]\n"
        'type = "sim"\n'
        "identification_s = 0.0\n"
        "block_size = 512\n"
        f"start_pose = {{ x = {pose.x}, y = {pose.y}, theta_deg = {math.degrees(pose.theta)} }}\n"
        "[source.room]\nabsorption = 0.9\n"
        f"{sources}"
        "[tdoa.tracker]\n"
        'mode = "band_coded"\n'
        f"source_bands_hz = [{bands}]\n" + extra
    )
    return path


@pytest.fixture(scope="module")
def taught(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("band")
    config = band_config(folder / "band.toml", HOME)
    out = folder / "home.json"
    result = aural("teach", "--config", str(config), "--out", str(out), "--seconds", "3")
    assert result.returncode == 0, result.stderr
    return config, out


def test_teaching_band_coded_sources_needs_no_identification(taught: tuple[Path, Path]) -> None:
    _, home_file = taught
    home = load_home(home_file)
    truth = ideal_tau(HOME, SOURCES, MICS, FieldModel.NEAR)
    np.testing.assert_allclose(home.tau_star(), truth, atol=15e-6)
    assert home.identity == {}  # the bands are the identity


def test_replay_of_band_coded_sources_servos_from_the_start(
    taught: tuple[Path, Path], tmp_path: Path
) -> None:
    config_file, home_file = taught
    pose = Pose2D(2.6, 1.3, math.radians(0.0))
    source = load_config(band_config(tmp_path / "start.toml", pose)).source
    wav = write_wav(tmp_path / "band.wav", render(source, [], 4.0))  # type: ignore[arg-type]
    log = tmp_path / "log.jsonl"
    result = aural(
        "replay", str(wav), "--home", str(home_file), "--config", str(config_file),
        "--out", str(log),
    )
    assert result.returncode == 0, result.stderr
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert all(r["servo_state"] != "identifying" for r in records)
    servoing = [r["t"] for r in records if r["servo_state"] == "servoing"]
    assert servoing and servoing[0] < 0.5  # from the first hops: nothing to identify
    truth = ideal_tau(pose, SOURCES, MICS, FieldModel.NEAR)
    taus = np.array([r["tau_s"] for r in records if r["t"] > 1.0], dtype=float)
    assert np.median(np.abs(taus - truth), axis=0).max() < 25e-6  # each band, its own source
    twists = np.array([r["twist"] for r in records])
    assert np.all(np.isfinite(twists)) and np.abs(twists).max() > 0


def test_teaching_refuses_a_band_coded_source_never_heard(tmp_path: Path) -> None:
    """Two sources are enough for a unicycle, but a band-coded source that is not tracked has
    no tau* worth storing (its band's track takes noise peaks; the identified mode falls back
    on the tau identified alone)."""
    config = band_config(
        tmp_path / "silent.toml", HOME, silent=2, extra='[microphones]\nbase_model = "unicycle"\n'
    )
    result = aural(
        "teach", "--config", str(config), "--out", str(tmp_path / "h.json"), "--seconds", "2"
    )
    assert result.returncode == 2
    assert "not tracked reliably" in result.stderr and "[2]" in result.stderr
    assert result.stderr.count("\n") == 1

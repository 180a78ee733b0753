"""The service's results do not depend on how the stream is cut into blocks.

A live device delivers 320-frame blocks, a replay reads 1024 or more; both must give the same
hops. ``HopSegments`` cuts every block at the tracker's hop ends: each hop's command is fed
back before the next hop, and the identification phases follow the hop grid.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from service.config import IdentificationConfig, ServiceConfig
from service.errors import ConfigError
from service.messages import AudioBlock
from service.pipeline.build import build_pipeline, teach
from service.pipeline.pipeline import HopResult
from service.pipeline.supervisor import ServoState
from service.scene import DEFAULT_SCENE
from service.sources import WavSourceConfig, make_source
from service.tracking.phases import HopSegments
from tests.helpers.recordings import IDENTIFY_S, SCENE_HOME, render, room_config, write_wav

FS = 16000


def blocks_of(samples: np.ndarray, first: int, sizes: list[int]) -> list[AudioBlock]:
    """``samples`` (n, 2) cut into consecutive blocks of ``sizes`` (cycled) from ``first``."""
    out, pos, k = [], 0, 0
    while pos < samples.shape[0]:
        size = sizes[k % len(sizes)]
        out.append(AudioBlock(samples[pos : pos + size], first + pos, FS, 0.0))
        pos, k = pos + size, k + 1
    return out


def test_cut_ends_every_piece_on_the_hop_grid() -> None:
    segments = HopSegments(frame_length=2048, hop=512)
    samples = np.arange(6000, dtype=np.float32).reshape(3000, 2)
    first = 123_456  # the stream need not start at 0
    whole = AudioBlock(samples, first, FS, 7.0)
    pieces = segments.cut(whole)
    assert [p.n_frames for p in pieces] == [512] * 5 + [440]
    assert [p.first_sample - first for p in pieces] == [0, 512, 1024, 1536, 2048, 2560]
    np.testing.assert_array_equal(np.concatenate([p.samples for p in pieces]), samples)
    assert all(p.wall_time == 7.0 and p.sample_rate == FS for p in pieces)
    inside = AudioBlock(samples[:100], first + 3100, FS, 0.0)
    assert segments.cut(inside) == [inside]  # no grid point inside: the block itself
    assert segments.segment_start(first + 3100) == first + 3072
    assert segments.segment_start(first + 3071) == first + 2560


def test_a_window_not_a_multiple_of_the_hop_starts_the_grid_at_the_remainder() -> None:
    segments = HopSegments(frame_length=2000, hop=512)  # hops end at 2000 + k 512
    samples = np.zeros((2600, 2), dtype=np.float32)
    pieces = segments.cut(AudioBlock(samples, 0, FS, 0.0))
    ends = np.cumsum([p.n_frames for p in pieces])
    assert ends.tolist() == [464, 976, 1488, 2000, 2512, 2600]
    assert segments.segment_start(100) == 0 and segments.segment_start(2100) == 2000


def test_the_grid_needs_a_first_block_and_positive_sizes() -> None:
    with pytest.raises(ConfigError, match="no block seen"):
        HopSegments(2048, 512).segment_start(0)
    with pytest.raises(ConfigError, match=">= 1"):
        HopSegments(2048, 0)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Identification (1 s per source), then 4 s of the three sources at the start pose."""
    samples = render(room_config(DEFAULT_SCENE.start.to_pose()), [], 3 * IDENTIFY_S + 4.0)
    return write_wav(tmp_path_factory.mktemp("blocks") / "start.wav", samples)


def config_for(path: Path, block_size: int = 512) -> ServiceConfig:
    return ServiceConfig(
        source=WavSourceConfig(path=path, block_size=block_size),
        n_sources=3,
        identification=IdentificationConfig(seconds_per_source=IDENTIFY_S),
    )


def hop_values(hop: HopResult) -> tuple:
    """Everything a hop publishes or feeds back, exactly."""
    sources = tuple((s.tau_s, s.std_s, s.confidence, s.state) for s in hop.tracks.sources)
    servo = hop.servo
    return (hop.tracks.time_s, sources, servo.decision.state, servo.decision.reason,
            tuple(hop.twist.as_array().tolist()), tuple(np.asarray(servo.tau_rate).tolist()),
            hop.identifying)


def test_replay_gives_the_same_hops_for_any_block_sizes(recording: Path) -> None:
    """Through identification and servoing (where each hop's command is the next hop's
    motion prior), hop for hop to the bit: hop-sized blocks, a live device's 320, a replay's
    1024 and 8192, and blocks of random sizes."""
    samples = sf.read(recording, dtype="float32")[0]
    config = config_for(recording)
    rng = np.random.default_rng(3)
    cuts = {"hop": [512], "320": [320], "1024": [1024], "8192": [8192],
            "random": rng.integers(1, 3000, size=64).tolist()}
    runs = {}
    for name, sizes in cuts.items():
        pipeline = build_pipeline(config, SCENE_HOME)
        runs[name] = [hop_values(h) for b in blocks_of(samples, 1000, sizes)
                      for h in pipeline.push(b)]
    reference = runs.pop("hop")
    moving = [v for v in reference if v[2] is ServoState.SERVOING and any(v[4])]
    assert len(reference) > 180 and len(moving) > 50  # the motion prior is at work
    assert {v[6] for v in reference} >= {0, 1, 2, None}  # and identification too
    for name, values in runs.items():
        assert len(values) == len(reference), name
        first_differing = next((i for i, (a, b) in enumerate(zip(reference, values, strict=True))
                                if a != b), None)
        assert first_differing is None, f"{name}: hop {first_differing} differs"


def test_teaching_gives_the_same_home_for_any_block_size(recording: Path) -> None:
    homes = []
    for block_size in (320, 512, 1500):
        config = config_for(recording, block_size)
        with make_source(config.source) as source:
            homes.append(teach(config, source, seconds=2.0))
    for home in homes[1:]:
        assert home.tau_star_s == homes[0].tau_star_s
        assert home.tau_spread_s == homes[0].tau_spread_s
        assert home.identity == homes[0].identity


@pytest.mark.parametrize(("seconds", "message"), [(30.0, "before the end of teaching at 33"),
                                                  (None, "during identification")])
def test_teaching_longer_than_the_recording_is_refused(recording: Path, seconds: float | None,
                                                       message: str) -> None:
    """The recording has 3 s of identification and 4 s of all sources: 30 s of teaching, or
    identification slots of 5 s, cannot be taught from it (teaching used to take what there
    was, silently)."""
    config = config_for(recording)
    if seconds is None:
        config = config.model_copy(
            update={"identification": IdentificationConfig(seconds_per_source=5.0)})
    with make_source(config.source) as source, pytest.raises(ConfigError, match=message):
        teach(config, source, seconds=seconds or 1.0)

"""The threaded runner publishes a twist at least once a period however the hops bunch: audio
in 100 ms blocks (three hops each, computed back to back) must not leave a base without a
command for longer than a period and a wake-up (the heartbeat used to go out only at its own
ticks, skipping one when a hop's twist had just gone out: gaps of up to ~2 periods)."""

from __future__ import annotations

import itertools
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from service.config import IdentificationConfig, ServiceConfig
from service.home import load_home
from service.messages import Twist2D
from service.pipeline.build import build_pipeline
from service.pipeline.runner import PipelineRunner
from service.scene import DEFAULT_SCENE
from service.sources import WavSourceConfig, make_source
from tests.helpers.bad_inputs import write_home
from tests.helpers.recordings import render, room_config, write_wav

WAKE_UP_S = 0.02  # a thread's wake-up on this shared host, with margin [s]


@pytest.mark.timeout(60)
def test_twists_come_at_least_once_a_period_when_hops_come_in_bursts(tmp_path: Path) -> None:
    wav = write_wav(tmp_path / "start.wav",
                    render(room_config(DEFAULT_SCENE.start.to_pose()), [], 7.0))
    config = ServiceConfig(
        source=WavSourceConfig(path=wav, block_size=1200, realtime=True), n_sources=3,
        identification=IdentificationConfig(seconds_per_source=1.0),
    )
    period = 1.0 / config.supervisor.publish_rate_hz
    home = load_home(write_home(tmp_path / "home.json"))
    sent: list[tuple[float, Twist2D]] = []
    with make_source(config.source) as source:
        runner = PipelineRunner(source, build_pipeline(config, home),
                                lambda t: sent.append((time.monotonic(), t)), None,
                                config.supervisor)
        counters = runner.run(threading.Event())
    assert counters.end_reason == "end_of_stream"
    moving = [t0 for t0, t in sent if np.any(t.as_array())]
    assert len(moving) > 40, "the base never servoed: the test shows nothing"
    times = [t0 for t0, _ in sent if moving[0] <= t0 <= moving[-1]]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    print(f"{len(times)} twists while servoing, longest gap {max(gaps) * 1e3:.1f} ms "
          f"(period {period * 1e3:.0f} ms)")
    assert max(gaps) <= period + WAKE_UP_S

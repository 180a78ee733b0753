"""Stopping the runner: the last twist it publishes is the zero, even when a hop was being
computed as the stop came (its twist would otherwise follow the zero and move the base on
until the base's own command timeout)."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from service.config import IdentificationConfig, ServiceConfig
from service.messages import Twist2D
from service.pipeline.build import build_pipeline
from service.pipeline.runner import PipelineRunner
from service.scene import DEFAULT_SCENE
from service.sources import WavSourceConfig, make_source
from tests.helpers.recordings import IDENTIFY_S, SCENE_HOME, render, room_config, write_wav


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    samples = render(room_config(DEFAULT_SCENE.start.to_pose()), [], 3 * IDENTIFY_S + 2.0)
    return write_wav(tmp_path_factory.mktemp("stop") / "start.wav", samples)


def test_no_twist_follows_the_final_zero(recording: Path) -> None:
    config = ServiceConfig(
        source=WavSourceConfig(path=recording, block_size=512, realtime=True),
        n_sources=3,
        identification=IdentificationConfig(seconds_per_source=IDENTIFY_S),
    )
    pipeline = build_pipeline(config, SCENE_HOME)
    stop, real_push, moving = threading.Event(), pipeline.push, []

    def push_as_the_stop_comes(block):  # the hop in flight when the stop is asked for
        results = real_push(block)
        if results and any(results[-1].twist.as_array()):
            moving.append(block.first_sample)
            if len(moving) == 5:  # a few moving twists out, then the stop during a hop
                stop.set()
                time.sleep(0.2)  # the caller's thread sends the final zero meanwhile
        return results

    pipeline.push = push_as_the_stop_comes  # type: ignore[method-assign]
    twists: list[Twist2D] = []
    with make_source(config.source) as source:
        runner = PipelineRunner(source, pipeline, twists.append, None, config.supervisor)
        counters = runner.run(stop)
    assert stop.is_set() and counters.end_reason == "stopped"
    assert any(any(t.as_array()) for t in twists)  # it was moving
    assert not any(twists[-1].as_array()), twists[-3:]

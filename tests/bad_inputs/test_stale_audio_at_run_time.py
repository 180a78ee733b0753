"""The threaded runner (the daemon's) never drives the robot on old audio: a hop whose block
arrived more than ``audio_timeout_s`` ago gives a zero twist however recently it was computed,
and a capture device declared lost holds the robot at the next tick, not ``audio_timeout_s``
after the last hop. The audio is a recording of the default room at the start pose (the base
must move: the twists before the fault show the test can fail), paced at real time."""

from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from service.config import IdentificationConfig, ServiceConfig
from service.home import load_home
from service.messages import AudioBlock, Twist2D
from service.pipeline.build import build_pipeline
from service.pipeline.runner import PipelineRunner, RunnerCounters
from service.pipeline.supervisor import SupervisorConfig
from service.scene import DEFAULT_SCENE
from service.sources import WavSourceConfig, make_source
from service.sources.alsa import DeviceLostError
from tests.helpers.bad_inputs import RATE, write_home
from tests.helpers.recordings import render, room_config, write_wav

FAULT_AT_S = 4.5  # stream time of the fault: 3 s of identification, then servoing [s]
SECONDS = 6.5


class Faulty:
    """A real paced WAV source; from FAULT_AT_S of stream time its blocks come stamped ``lag_s``
    earlier than they arrived (a capture that got them late), or it raises DeviceLostError for
    ``lost_s`` (the ALSA source's loss, retried every 50 ms) and then delivers again."""

    def __init__(self, source, lag_s: float = 0.0, lost_s: float = 0.0) -> None:
        self.source, self.lag_s, self.lost_s = source, lag_s, lost_s
        self.lost_from: float | None = None
        self.raised = 0

    def read(self) -> AudioBlock | None:
        block = self.source.read()
        if block is None or block.first_sample < FAULT_AT_S * RATE:
            return block
        if self.lost_s and (self.lost_from is None or
                            time.monotonic() < self.lost_from + self.lost_s):
            if self.lost_from is None:
                self.lost_from = time.monotonic()
            self.raised += 1
            time.sleep(0.05)
            raise DeviceLostError("capture device 'mics': no audio for 0.3 s")
        return dataclasses.replace(block, wall_time=block.wall_time - self.lag_s)


def _run(tmp_path: Path, faulty: dict[str, float], audio_timeout_s: float
         ) -> tuple[list[tuple[float, Twist2D]], list[dict], RunnerCounters, Faulty]:
    wav = write_wav(tmp_path / "start.wav",
                    render(room_config(DEFAULT_SCENE.start.to_pose()), [], SECONDS))
    config = ServiceConfig(
        source=WavSourceConfig(path=wav, block_size=512, realtime=True), n_sources=3,
        identification=IdentificationConfig(seconds_per_source=1.0),
        supervisor=SupervisorConfig(audio_timeout_s=audio_timeout_s),
    )
    home = load_home(write_home(tmp_path / "home.json"))
    twists: list[tuple[float, Twist2D]] = []
    statuses: list[dict] = []
    stop = threading.Event()
    timer = threading.Timer(30.0, stop.set)  # a hang fails below, not the whole session
    timer.start()
    try:
        with make_source(config.source) as wav_source:
            source = Faulty(wav_source, **faulty)
            runner = PipelineRunner(
                source, build_pipeline(config, home),
                lambda t: twists.append((time.monotonic(), t)), statuses.append,
                config.supervisor, status_every=1,
            )
            counters = runner.run(stop)
    finally:
        timer.cancel()
    return twists, statuses, counters, source


def _moving(twist: Twist2D) -> bool:
    return bool(np.any(twist.as_array()))


@pytest.mark.timeout(60)
def test_hops_of_audio_that_arrived_too_long_ago_give_zero_twists(tmp_path: Path) -> None:
    twists, statuses, counters, _ = _run(tmp_path, {"lag_s": 1.0}, audio_timeout_s=0.2)
    assert counters.end_reason == "end_of_stream" and counters.hops > 150
    moving = [t0 for t0, t in twists if _moving(t)]
    assert moving, "the base never moved: the test shows nothing"
    # from the first late block on, nothing moves (the blocks still make hops)
    assert counters.hops * 512 / RATE > FAULT_AT_S + 1.0
    last_moving = max(moving)
    after = [t for t0, t in twists if t0 > last_moving]
    assert len(after) > 20 and not any(_moving(t) for t in after)
    late = [s for s in statuses if s.get("reason") == "no_audio"]
    assert len(late) > 10


@pytest.mark.timeout(60)
def test_a_lost_device_holds_the_robot_at_the_next_tick(tmp_path: Path) -> None:
    # an audio timeout far longer than the loss: only the loss itself can hold the robot
    twists, statuses, counters, source = _run(tmp_path, {"lost_s": 1.0}, audio_timeout_s=3.0)
    assert source.lost_from is not None and source.raised > 10
    before = [t for t0, t in twists if t0 < source.lost_from]
    assert any(_moving(t) for t in before), "the base never moved: the test shows nothing"
    tick = 1.0 / SupervisorConfig().publish_rate_hz
    held = [t for t0, t in twists
            if source.lost_from + tick + 0.05 < t0 < source.lost_from + source.lost_s]
    assert len(held) >= 10 and not any(_moving(t) for t in held)
    # once audio is back the robot servos again, and the outage counts once
    assert any(_moving(t) for t0, t in twists if t0 > source.lost_from + source.lost_s)
    assert counters.device_losses == 1
    assert counters.last_source_error == ""
    during = [s for s in statuses if s.get("reason") == "no_audio" and s.get("detail")]
    assert during and "no audio for 0.3 s" in during[0]["detail"]

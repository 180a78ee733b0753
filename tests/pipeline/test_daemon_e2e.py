"""End to end over Zenoh on 127.0.0.1: the demo's closed loop, and the daemon holding still."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from service.config import ServiceConfig
from service.messages import Twist2D
from service.pipeline.build import build_pipeline
from service.pipeline.runner import PipelineRunner
from service.scene import DEFAULT_SCENE
from service.sources import WavSourceConfig, make_source
from tests.helpers.recordings import SCENE_HOME, render, room_config, write_wav

pytestmark = pytest.mark.zenoh


def demo(*args: str) -> dict:
    result = subprocess.run(
        [sys.executable, "-m", "service", "demo", "--json", "--max-time", "50", *args],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert result.returncode in (0, 1), result.stderr
    return json.loads(result.stdout)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("model", ["holonomic", "unicycle"])
def test_demo_homes_through_the_bus_at_gamma_0_9(model: str, tmp_path: Path) -> None:
    summary = demo("--gamma", "0.9", "--model", model, "--out", str(tmp_path))
    assert summary["converged"], summary
    assert summary["final_position_error_m"] <= 0.05
    assert summary["final_heading_error_deg"] <= 2.0
    assert Path(summary["plot"]).stat().st_size > 10_000


def test_runner_holds_still_on_bad_audio_and_never_sends_non_finite(tmp_path: Path) -> None:
    """NaN, then silence, in the middle of a recording: the twist goes to zero with a reason
    and every twist sent is finite."""
    start = DEFAULT_SCENE.start.to_pose()
    samples = render(room_config(start), [], 9.0)
    samples[6 * 16000 : 7 * 16000] = np.nan
    samples[7 * 16000 : 8 * 16000] = 0.0
    wav = write_wav(tmp_path / "broken.wav", samples)
    config = ServiceConfig(
        source=WavSourceConfig(path=wav, block_size=512, realtime=True), n_sources=3
    ).model_copy(
        update={
            "identification": ServiceConfig().identification.model_copy(
                update={"seconds_per_source": 1.0}
            )
        }
    )
    home = SCENE_HOME
    twists: list[Twist2D] = []
    statuses: list[dict] = []
    with make_source(config.source) as source:
        runner = PipelineRunner(
            source,
            build_pipeline(config, home),
            twists.append,
            statuses.append,
            config.supervisor,
            status_every=1,
        )
        counters = runner.run(threading.Event())
    assert counters.end_reason == "end_of_stream"
    values = np.array([t.as_array() for t in twists])
    assert np.all(np.isfinite(values))
    assert np.array_equal(values[-1], np.zeros(3))  # always ends on a zero twist
    times = [s.get("time_s") for s in statuses]
    moving = [s for s, t in zip(statuses, times, strict=True) if t is not None and 4.0 < t < 6.0]
    assert any(s["state"] == "servoing" for s in moving)
    bad = [s for s in statuses if s.get("time_s") is not None and 6.7 < s["time_s"] < 8.0]
    assert bad and all(s["state"] == "hold" for s in bad), [s["reason"] for s in bad]
    assert all(s["twist"] == {"linear_x": 0.0, "linear_y": 0.0, "angular_z": 0.0} for s in bad)

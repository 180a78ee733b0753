"""Bad samples in the middle of a run (NaN, Inf, clipping, silence, DC offset): the twist goes
to zero at once with a reason and servoing resumes after; no twist is ever non-finite.

A recording of the default room at the start pose (3 s of identification, then all sources) is
rendered once; each case damages 1.5 s of it, [5.0, 6.5) s, and replays it through the same
stages as the daemon (``service.replay.replay``, one HopResult per hop).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from service.config import ServiceConfig
from service.home import load_home
from service.pipeline.build import build_pipeline
from service.pipeline.runner import PipelineRunner
from service.replay import replay, replay_config
from service.scene import DEFAULT_SCENE
from service.sources import make_source
from tests.helpers.bad_inputs import RATE, write_home
from tests.helpers.recordings import render, room_config, write_wav

BAD_FROM, BAD_TO = 5.0, 6.5  # damaged stretch [s]
HOP_S = 512 / RATE
FRAME_S = 2048 / RATE
HOLD_REASONS = {"feature_lost", "low_confidence"}


@pytest.fixture(scope="module")
def clean() -> np.ndarray:
    return render(room_config(DEFAULT_SCENE.start.to_pose()), [], 8.0)


@pytest.fixture(scope="module")
def home(tmp_path_factory: pytest.TempPathFactory):
    return load_home(write_home(tmp_path_factory.mktemp("home") / "home.json"))


def _nan(x: np.ndarray, a: int, b: int) -> None:
    x[a:b] = np.nan


def _inf(x: np.ndarray, a: int, b: int) -> None:
    x[a:b:7, 0] = np.inf
    x[a + 3 : b : 11, 1] = -np.inf


def _clip(x: np.ndarray, a: int, b: int) -> None:
    x[a:b] = np.clip(x[a:b] * 40, -1.0, 1.0)  # full-scale clipping, 32 dB too loud


def _silence(x: np.ndarray, a: int, b: int) -> None:
    x[a:b] = 0.0


def _hops(samples: np.ndarray, home, folder: Path, name: str) -> list:
    wav = write_wav(folder / f"{name}.wav", samples)
    return list(replay(replay_config(ServiceConfig(n_sources=3), wav, home, 1.0), home))


def _record(hop) -> tuple[float, str, str, np.ndarray]:
    d = hop.servo.decision
    return hop.tracks.time_s, d.state.value, d.reason.value, hop.twist.as_array()


@pytest.mark.parametrize(
    "damage", [_nan, _inf, _clip, _silence], ids=["nan", "inf", "clipping", "silence"]
)
def test_bad_stretch_holds_at_once_with_a_reason_then_resumes(
    damage: Callable[[np.ndarray, int, int], None], clean: np.ndarray, home, tmp_path: Path
) -> None:
    samples = clean.copy()
    damage(samples, int(BAD_FROM * RATE), int(BAD_TO * RATE))
    records = [_record(h) for h in _hops(samples, home, tmp_path, damage.__name__)]
    assert all(np.isfinite(r[3]).all() for r in records)
    before = [r for r in records if 4.0 <= r[0] < BAD_FROM]
    assert before and all(r[1] == "servoing" and np.any(r[3]) for r in before)
    # every hop whose analysis window reaches one hop into the damage holds still, with a reason
    inside = [r for r in records if BAD_FROM + HOP_S <= r[0] < BAD_TO]
    assert inside
    for t, state, reason, twist in inside:
        assert state == "hold" and reason in HOLD_REASONS, (t, state, reason)
        assert not np.any(twist), (t, twist)
    after = [r for r in records if r[0] >= BAD_TO + FRAME_S + 0.2]
    stopped = [r[:3] for r in after if r[1] != "servoing"]
    assert after and not stopped, stopped[:5]


def test_dc_offset_changes_nothing(clean: np.ndarray, home, tmp_path: Path) -> None:
    """+0.4 FS of DC on microphone 1 only: GCC-PHAT's band (50 Hz up) ignores it; the delays
    equal the clean run's within 0.01 us and the robot keeps servoing."""
    offset = clean.copy()
    offset[:, 0] += 0.4
    runs = [_hops(x, home, tmp_path, name) for x, name in ((clean, "clean"), (offset, "dc"))]
    assert len(runs[0]) == len(runs[1])
    for a, b in zip(*runs, strict=True):
        if a.tracks.time_s > 3.5:
            np.testing.assert_allclose(b.tracks.taus(), a.tracks.taus(), atol=1e-8)
            assert b.servo.decision.state.value == "servoing"
            assert np.all(np.isfinite(b.twist.as_array()))


def test_silence_from_the_start_holds_the_daemon_with_reason_identification(
        home, tmp_path: Path) -> None:
    """Nothing to identify: the threaded runner with the daemon's pipeline keeps running to the
    end of the file (paced at real time, as a device), every twist it sends is zero, and the
    statuses after the first slot hold with reason 'identification' and the error in one
    line."""
    wav = write_wav(tmp_path / "silence.wav", np.zeros((round(1.6 * RATE), 2), np.float32))
    config = replay_config(ServiceConfig(n_sources=3), wav, home, 1.0)
    config = config.model_copy(update={"source": config.source.model_copy(
        update={"realtime": True})})
    twists, statuses = [], []
    stop = threading.Event()
    timer = threading.Timer(20.0, stop.set)  # a hang fails below, not the whole session
    timer.start()
    try:
        with make_source(config.source) as source:
            runner = PipelineRunner(
                source,
                build_pipeline(config, home, hold_on_contradiction=True),
                twists.append,
                statuses.append,
                config.supervisor,
                status_every=1,
            )
            counters = runner.run(stop)
    finally:
        timer.cancel()
    assert not stop.is_set(), "the runner did not end by itself"
    assert counters.end_reason == "end_of_stream" and not counters.errors
    assert twists and not any(np.any(t.as_array()) for t in twists)
    held = [s for s in statuses if s["reason"] == "identification"]
    assert held and all(s["state"] == "hold" for s in held)
    assert "source S1: no usable hop during its identification" in held[-1]["detail"]
    assert "\n" not in held[-1]["detail"]

"""The capture device stops mid-run (a real ALSA device: the ``file`` plugin fed from a FIFO
whose writer stops), then disappears, then comes back; the daemon's runner must hold the robot
within 200 ms, say why, retry with a growing backoff, and servo again when audio returns."""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fault_helpers import IDENTIFY_S, Recorder, ResumingWriter, render_start, to_int16, write_home

from service.config import IdentificationConfig, ServiceConfig
from service.daemon import RunLog
from service.home import load_home
from service.messages import AudioBlock
from service.pipeline.build import build_pipeline
from service.pipeline.runner import PipelineRunner
from service.sources import AlsaSourceConfig, make_source
from service.sources.alsa import DeviceLostError
from service.sources.base import SourceStats
from tests.helpers.alsa import HAVE_PORTAUDIO, NO_PORTAUDIO_REASON, Devices, write_asoundrc

pytestmark = [
    pytest.mark.alsa,
    pytest.mark.timeout(60),
    pytest.mark.skipif(not HAVE_PORTAUDIO, reason=NO_PORTAUDIO_REASON),
]

RATE = 16000
STALL_AFTER_S = 3 * IDENTIFY_S + 2.5  # identification, then 2.5 s of servoing
AUDIO_TIMEOUT_S = 0.2  # the supervisor default: the robot holds this long after the last hop
STALL_TIMEOUT_S = 0.3
FAILED_ATTEMPTS = 5


class ObservedSource:
    """The real AlsaSource, with every DeviceLostError it raises recorded (time, message)."""

    def __init__(self, source) -> None:
        self.source = source
        self.losses = Recorder()

    def read(self) -> AudioBlock | None:
        try:
            return self.source.read()
        except DeviceLostError as exc:
            self.losses(str(exc))
            raise

    @property
    def stats(self) -> SourceStats:
        return self.source.stats


class Warnings(logging.Handler):
    """The daemon logger's records with one message."""

    def __init__(self, message: str) -> None:
        super().__init__(logging.WARNING)
        self.message = message
        self.items: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        if record.getMessage() == self.message:
            self.items.append(record)


@pytest.fixture
def lost_frames() -> Iterator[Warnings]:
    logger = logging.getLogger("aural_servo.daemon")
    handler, level = Warnings("capture frames lost"), logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    yield handler
    logger.removeHandler(handler)
    logger.setLevel(level)


def _moving(twist) -> bool:
    return bool(np.any(twist.as_array()))


def test_device_stall_loss_and_return(
    devices: Devices, tmp_path: Path, lost_frames: Warnings
) -> None:
    audio = to_int16(render_start(STALL_AFTER_S + 4.0))
    writer = ResumingWriter(
        devices.fifo("mics"),
        audio,
        chunk=1024,
        period_s=1024 / RATE,  # ALSA reads whole periods
        stall_after=round(STALL_AFTER_S * RATE),
    )
    devices.start(mics=writer)
    source_config = AlsaSourceConfig(
        device="mics",
        block_size=512,
        stall_timeout_s=STALL_TIMEOUT_S,
        backoff_initial_s=0.05,
        backoff_max_s=0.8,
        close_timeout_s=0.3,
    )
    config = ServiceConfig(
        source=source_config,
        n_sources=3,
        identification=IdentificationConfig(seconds_per_source=IDENTIFY_S),
    )
    home = load_home(write_home(tmp_path / "home.json"))
    twists, statuses, sent = Recorder(), Recorder(), Recorder()
    stop = threading.Event()
    with make_source(config.source) as alsa:
        source = ObservedSource(alsa)
        runner = PipelineRunner(
            source,
            build_pipeline(config, home),
            twists,
            statuses,
            config.supervisor,
            status_every=1,
            on_sent=sent,
        )
        run_log = RunLog(runner, period_s=0.5)
        thread = threading.Thread(target=runner.run, args=(stop, run_log.tick), daemon=True)
        thread.start()
        try:
            # 1. servoing on live audio, then the writer stops: the device stalls, and its
            #    stream cannot even be closed (PortAudio's callback thread is stuck in read())
            assert twists.wait_for(lambda items: any(_moving(t) for _, t in items), 20)
            assert writer.stalled.wait(20)
            assert source.losses.wait_for(lambda e: len(e) >= 1 + FAILED_ATTEMPTS, 20)
            # 2. it is unplugged: audio flows again into nothing (the stuck close completes)
            #    and the reopen attempts now fail because the device is gone
            write_asoundrc(devices.home, {}, RATE)
            writer.resume.set()
            assert source.losses.wait_for(lambda e: "cannot open" in e[-1][1], 20)
            assert statuses.wait_for(lambda e: "cannot open" in e[-1][1]["detail"], 5)
            outage = twists.snapshot()
            # 3. it is plugged in again
            write_asoundrc(devices.home, {"mics": writer.fifo}, RATE)
            back = time.monotonic()
            assert twists.wait_for(
                lambda items: any(t0 > back and _moving(t) for t0, t in items), 20
            ), "servoing did not resume"
            resumed = next(t0 for t0, t in twists.snapshot() if t0 > back and _moving(t))
        finally:
            stop.set()
            thread.join(10)
        run_log.finish()
        assert alsa.stats.reopens == 1
    # one outage, however many reopen attempts failed during it; its message cleared after it
    assert runner.counters.device_losses == 1
    assert runner.counters.last_source_error == ""
    # the device's own counters reach the status, and the frames lost in the outage a warning
    final = statuses.snapshot()[-1][1]["source_stats"]
    assert final["device_losses"] == final["reopens"] == 1, final
    assert final["dropped_frames"] > 0 and final["blocks"] == alsa.stats.blocks, final
    assert lost_frames.items, "no warning for the frames lost in the outage"
    assert lost_frames.items[-1].fields["dropped_frames"] == final["dropped_frames"]  # all said

    all_twists = twists.snapshot()
    assert all(np.isfinite(t.as_array()).all() for _, t in all_twists)
    # zero twist within 200 ms of the last hop (the last audio the service got); until then
    # the heartbeat repeats the last command
    last_moving = max(t0 for t0, t in outage if _moving(t))
    first_zero = min(t0 for t0, t in outage if t0 > last_moving)
    last_hop = max(r.arrival_s for t0, r in sent.snapshot() if r is not None and t0 < first_zero)
    held = first_zero - last_hop
    after_writer = first_zero - writer.stall_time
    assert held <= AUDIO_TIMEOUT_S + 0.03, held  # the hop's processing and a wake-up
    assert not any(_moving(t) for t0, t in all_twists if first_zero <= t0 < back)
    # the status says why: no audio, then what the source reported
    during = [s for t0, s in statuses.snapshot() if first_zero < t0 < back]
    assert during and all((s["state"], s["reason"]) == ("hold", "no_audio") for s in during)
    details = [s["detail"] for s in during]
    assert any(f"no audio for {STALL_TIMEOUT_S:g} s" in d for d in details), set(details)
    assert any("still closing" in d for d in details), set(details)
    assert any("cannot open" in d and "will retry" in d for d in details), set(details)
    # reopen attempts with a growing backoff (each attempt raises DeviceLostError)
    losses = source.losses.snapshot()
    attempts = [t0 for t0, _ in losses]
    gaps = np.diff(attempts[1 : 1 + FAILED_ATTEMPTS + 1])
    assert gaps[-1] >= 3 * gaps[0], gaps
    assert all(b >= a - 0.03 for a, b in itertools.pairwise(gaps)), gaps  # never shrinking
    print(
        f"last hop -> zero twist {held * 1e3:.0f} ms (writer stop -> zero {after_writer * 1e3:.0f}"
        f" ms); stall detected {(attempts[0] - last_hop) * 1e3:.0f} ms after the last hop; "
        f"reopen gaps [ms] {np.round(gaps * 1e3).astype(int).tolist()}; audio back -> servoing "
        f"{(resumed - back) * 1e3:.0f} ms"
    )

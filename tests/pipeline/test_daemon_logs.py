"""The daemon's structured log while something is wrong: the metrics line goes out every period
whatever the state (hold/no_audio when no hop is fresh), the loss of the capture device and its
return are each said once, and dropped blocks are counted in a warning."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from service.bus import BusConfig, SessionMode, open_session
from service.config import IdentificationConfig, ServiceConfig
from service.daemon import RunLog, run_daemon
from service.messages import AudioBlock
from service.pipeline.build import build_pipeline
from service.pipeline.runner import PipelineRunner
from service.sources import WavSourceConfig, make_source
from service.sources.alsa import DeviceLostError
from tests.helpers.net import free_port
from tests.helpers.recordings import SCENE_HOME

RATE = 16000
LOST_ERROR = "capture device 'mics': cannot open (unplugged)"


class Lines(logging.Handler):
    """The daemon logger's records, as (monotonic time [s], record)."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.items: list[tuple[float, logging.LogRecord]] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.items.append((time.monotonic(), record))

    def named(self, msg: str) -> list[tuple[float, dict]]:
        return [(t, getattr(r, "fields", {})) for t, r in self.items if r.getMessage() == msg]


@pytest.fixture
def lines() -> Iterator[Lines]:
    logger = logging.getLogger("aural_servo.daemon")
    handler, level = Lines(), logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    yield handler
    logger.removeHandler(handler)
    logger.setLevel(level)


def noise_wav(path: Path, seconds: float) -> Path:
    rng = np.random.default_rng(0)
    sf.write(path, (rng.standard_normal((round(seconds * RATE), 2)) * 0.1), RATE, "FLOAT")
    return path


def wav_config(wav: Path, block_size: int, **bus: object) -> ServiceConfig:
    return ServiceConfig(
        source=WavSourceConfig(path=wav, block_size=block_size, realtime=True),
        n_sources=3,
        identification=IdentificationConfig(seconds_per_source=1.0),
        bus=BusConfig(**bus),
    )


@pytest.mark.zenoh
@pytest.mark.timeout(60)
def test_metrics_line_every_period_while_no_hop_is_fresh(tmp_path: Path, lines: Lines) -> None:
    """1 s blocks: each brings a burst of hops, fresh for audio_timeout_s (0.2 s), then none
    for 0.8 s; a metrics line must still go out every 0.25 s, saying hold/no_audio."""
    port = free_port()
    config = wav_config(
        noise_wav(tmp_path / "noise.wav", 4.0),
        block_size=RATE,
        mode=SessionMode.PEER,
        listen=(f"tcp/127.0.0.1:{port}",),
        connect=(),
    )
    with open_session(config.bus) as session:
        counters = run_daemon(config, SCENE_HOME, threading.Event(), session, None, 0.25)
    assert counters.end_reason == "end_of_stream" and counters.hops > 0
    metrics = lines.named("metrics")
    assert len(metrics) >= 8, metrics
    times = [t for t, _ in metrics]
    assert max(np.diff(times)) < 0.8, np.diff(times)
    held = [f for _, f in metrics if (f["state"], f["reason"]) == ("hold", "no_audio")]
    assert any(f["runner"]["hops"] > 0 for f in held), metrics  # between the bursts
    assert all(f["runner"]["blocks_dropped"] == 0 for _, f in metrics)
    assert not lines.named("audio blocks dropped")


class Unplugged:
    """A real WAV source whose device goes away for ``lost_s`` [s] after ``after_blocks``
    blocks: read() raises DeviceLostError every 0.1 s meanwhile, as AlsaSource does while it
    retries; then the file goes on where it was, its blocks now overdue (a burst)."""

    def __init__(self, source, after_blocks: int, lost_s: float) -> None:
        self.source, self.after_blocks, self.lost_s = source, after_blocks, lost_s
        self.blocks = 0
        self.lost_until: float | None = None

    def read(self) -> AudioBlock | None:
        if self.blocks == self.after_blocks:
            if self.lost_until is None:
                self.lost_until = time.monotonic() + self.lost_s
            if time.monotonic() < self.lost_until:
                time.sleep(0.1)
                raise DeviceLostError(LOST_ERROR)
        self.blocks += 1
        return self.source.read()


@pytest.mark.timeout(60)
def test_device_loss_resume_and_drops_are_logged(tmp_path: Path, lines: Lines) -> None:
    config = wav_config(noise_wav(tmp_path / "noise.wav", 4.0), block_size=512)
    with make_source(config.source) as wav:
        source = Unplugged(wav, after_blocks=round(1.5 * RATE / 512), lost_s=1.0)
        runner = PipelineRunner(
            source,
            build_pipeline(config, SCENE_HOME),
            lambda t: None,
            None,
            config.supervisor,
            queue_blocks=1,
        )
        run_log = RunLog(runner, period_s=0.2)
        counters = runner.run(threading.Event(), run_log.tick)
    assert counters.end_reason == "end_of_stream" and counters.device_losses >= 1
    assert counters.blocks_dropped > 0  # the overdue burst after the outage overflows
    lost, resumed = lines.named("capture device lost"), lines.named("capture resumed")
    assert [f for _, f in lost] == [{"error": LOST_ERROR, "device_losses": 1}]
    assert len(resumed) == 1 and resumed[0][0] > lost[0][0], resumed
    assert 0.8 <= resumed[0][1]["outage_s"] <= 1.5, resumed
    during = [f for t, f in lines.named("metrics") if lost[0][0] < t < resumed[0][0]]
    assert len(during) >= 3, during
    for fields in during:
        assert (fields["state"], fields["reason"]) == ("hold", "no_audio"), fields
    # the capture thread logs the loss; a metrics line written before the processing thread
    # has seen it holds on stale audio with no detail yet: the details are '' then the error
    details = [f["detail"] for f in during]
    assert set(details) <= {"", LOST_ERROR} and details[-1] == LOST_ERROR, details
    assert details == sorted(details, key=lambda d: d == LOST_ERROR), details
    assert during[-1]["runner"]["device_losses"] >= 1
    drops = lines.named("audio blocks dropped")
    last = lines.named("metrics")[-1][1]["runner"]["blocks_dropped"]
    assert drops and sum(f["new"] for _, f in drops) == drops[-1][1]["blocks_dropped"] == last
    assert all(r.levelno == logging.WARNING for _, r in lines.items if "lost" in r.getMessage())

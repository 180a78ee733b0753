"""``aural-servo bench soak [--hours 1]``: hours of audio through the daemon's threaded runner.

A recording of the default room (the microphones static at the start pose, so the servo
commands motion at every hop and never converges) is rendered once: the identification
phase, then ``--loop-seconds`` of all sources together, which is replayed in a loop until
``--hours`` of audio have gone through. The runner publishes every twist and a status at
5 Hz through real publishers on a Zenoh peer session that listens and connects nowhere.

"As fast as possible" without the capture thread outrunning the pipeline (which would only
measure how fast a file is read: the runner drops the oldest block when its queue is full, as
with a live device): the source waits while the runner's queue holds ``--max-backlog`` blocks
or more, so the queue high-water mark is at most that + 1 and a drop would mean the runner
lost a block on its own. Printed: the speed of the synchronous pipeline alone (a short
calibration replay) and of the soak, RSS after warm-up and at the end (growth, target <= 5 MB)
with its fitted slope per hour of audio, the queue high-water mark, drops, hops, twists.
"""

from __future__ import annotations

import argparse
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from service.cli.common import positive_float, positive_int
from service.messages import AudioBlock

IDENTIFY_S = 1.0
WARM_UP_FRACTION = 0.05  # RSS reference: after this fraction of the audio (caches, arenas)
WARM_UP_MIN_S = 60.0  # ... and at least this much audio [s] (half of it for short runs)
RSS_TARGET_MB = 5.0


def rss_bytes() -> int:
    """Resident set size of this process [bytes] (Linux /proc)."""
    with open("/proc/self/statm") as handle:
        return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


class LoopingSource:
    """Frame source: ``samples`` once, then ``samples[loop_from:]`` again and again, until
    ``total_s`` of audio; paced at ``speed`` x real time (0: unpaced), and holding back while
    ``backlog()`` says the consumer is behind. Blocks of ``block_size`` frames,
    ``first_sample`` continuous."""

    def __init__(
        self,
        samples: np.ndarray,
        loop_from: int,
        sample_rate: int,
        block_size: int,
        total_s: float,
        speed: float,
        backlog: Callable[[], bool] = lambda: False,
    ) -> None:
        self._backlog = backlog
        self._samples = np.ascontiguousarray(samples, dtype=np.float32)
        self._loop_from = loop_from
        self.sample_rate, self.block_size = sample_rate, block_size
        self._end = round(total_s * sample_rate)
        self._speed = speed
        self._next = 0
        self._pos = 0
        self._t0: float | None = None

    def read(self) -> AudioBlock | None:
        if self._next >= self._end:
            return None
        n = min(self.block_size, self._end - self._next)
        if self._pos + n > self._samples.shape[0]:
            self._pos = self._loop_from
        block = self._samples[self._pos : self._pos + n]
        self._pace()
        out = AudioBlock(block.copy(), self._next, self.sample_rate, time.monotonic())
        self._pos += n
        self._next += n
        return out

    def _pace(self) -> None:
        """Sleep until the block is due at ``speed`` x real time and the consumer has room
        (pacing, not synchronisation: nothing is lost if a wait is too short)."""
        while self._backlog():
            time.sleep(0.004)  # a block is ~2.5 ms at 12x; the backlog holds 8
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
        if self._speed > 0:
            due = self._t0 + self._next / (self.sample_rate * self._speed)
            if due > now:
                time.sleep(due - now)


@dataclass
class RssLog:
    """RSS samples (audio time [s], RSS [bytes]) taken from the runner's tick callback."""

    every_s: float
    samples: list[tuple[float, int]] = field(default_factory=list)
    _next_wall: float = 0.0

    def maybe_sample(self, audio_s: float) -> None:
        now = time.monotonic()
        if now >= self._next_wall:
            self._next_wall = now + self.every_s
            self.samples.append((audio_s, rss_bytes()))


def _render(config: Any, seconds: float) -> np.ndarray:
    from service.sources import make_source

    chunks = []
    with make_source(config.source) as source:
        while (block := source.read()) is not None and block.start_time < seconds:
            chunks.append(block.samples)
    return np.concatenate(chunks)


def _setup(loop_seconds: float) -> tuple[Any, Any, np.ndarray]:
    """(service config, taught home, rendered recording) for the default room."""
    from service.bus import BusConfig, SessionMode
    from service.config import IdentificationConfig, ServiceConfig
    from service.demo import teach_in_room
    from service.scene import DEFAULT_SCENE
    from service.sources import RoomConfig, SimSourceConfig

    room = SimSourceConfig(
        room=RoomConfig(absorption=0.9), identification_s=IDENTIFY_S, block_size=512
    )
    config = ServiceConfig(
        source=room,
        identification=IdentificationConfig(seconds_per_source=IDENTIFY_S),
        bus=BusConfig(mode=SessionMode.PEER, listen=(), connect=()),
    )
    home = teach_in_room(config, DEFAULT_SCENE.home.to_pose())
    samples = _render(config, 3 * IDENTIFY_S + loop_seconds)
    return config, home, samples


def calibrate(config: Any, home: Any, samples: np.ndarray, seconds: float) -> float:
    """Speed [audio s / wall s] of the synchronous pipeline over ``seconds`` of the loop."""
    from service.pipeline.build import build_pipeline

    loop_from = round(3 * IDENTIFY_S * config.source.sample_rate)
    total = 3 * IDENTIFY_S + seconds
    source = LoopingSource(samples, loop_from, config.source.sample_rate, 512, total, 0.0)
    pipeline = build_pipeline(config, home)
    started = time.perf_counter()
    while (block := source.read()) is not None:
        pipeline.push(block)
    return total / (time.perf_counter() - started)


def soak(config: Any, home: Any, samples: np.ndarray, hours: float, max_backlog: int) -> dict:
    """Run ``hours`` of audio through the threaded runner as fast as it goes; figures."""
    from service.bus import StatusPublisher, TwistPublisher, open_session
    from service.pipeline.build import build_pipeline
    from service.pipeline.runner import PipelineRunner

    rate = config.source.sample_rate
    total_s = hours * 3600.0
    runners: list[PipelineRunner] = []
    source = LoopingSource(
        samples,
        round(3 * IDENTIFY_S * rate),
        rate,
        512,
        total_s,
        0.0,
        lambda: bool(runners) and runners[0].queue_depth >= max_backlog,
    )
    rss = RssLog(every_s=1.0)
    with (
        open_session(config.bus) as session,
        TwistPublisher(session, config.bus) as twists,
        StatusPublisher(session, config.bus) as status,
    ):
        runner = PipelineRunner(
            source, build_pipeline(config, home), twists.publish, status.publish, config.supervisor
        )
        runners.append(runner)
        rss.maybe_sample(0.0)
        started = time.perf_counter()
        counters = runner.run(
            threading.Event(), lambda _r: rss.maybe_sample(runner.counters.audio_s)
        )
        wall = time.perf_counter() - started
    rss.samples.append((counters.audio_s, rss_bytes()))
    return {"counters": counters, "wall_s": wall, "rss": rss.samples, "total_s": total_s}


def _rss_figures(samples: list[tuple[float, int]], total_s: float) -> tuple[float, float, float]:
    """(RSS after warm-up [MB], growth since then [MB], fitted slope [MB per audio hour])."""
    audio = np.array([a for a, _ in samples])
    mb = np.array([r for _, r in samples]) / 2**20
    warm_up = min(max(WARM_UP_FRACTION * total_s, WARM_UP_MIN_S), total_s / 2)
    after = audio >= warm_up
    if after.sum() < 2:
        return float(mb[-1]), 0.0, 0.0
    slope = np.polyfit(audio[after] / 3600.0, mb[after], 1)[0]
    return float(mb[after][0]), float(mb[-1] - mb[after][0]), float(slope)


def main(hours: float, loop_seconds: float, max_backlog: int, calibrate_s: float) -> int:
    config, home, samples = _setup(loop_seconds)
    speed = calibrate(config, home, samples, calibrate_s)
    print(
        f"synchronous pipeline alone: {speed:.1f}x real time; soak: {hours * 60:.1f} min of "
        f"audio (a {loop_seconds:.0f} s loop after a {3 * IDENTIFY_S:.0f} s identification), "
        f"source held back at {max_backlog} queued blocks",
        flush=True,
    )
    out = soak(config, home, samples, hours, max_backlog)
    c = out["counters"]
    base_mb, growth_mb, slope = _rss_figures(out["rss"], out["total_s"])
    verdict = "within" if growth_mb <= RSS_TARGET_MB else "ABOVE"
    print(
        f"audio {c.audio_s / 60:.1f} min in {out['wall_s'] / 60:.1f} min "
        f"({c.audio_s / out['wall_s']:.1f}x real time; processing {c.realtime_factor:.1f}x)"
    )
    print(
        f"RSS after warm-up {base_mb:.1f} MB, at the end {base_mb + growth_mb:.1f} MB: growth "
        f"{growth_mb:+.2f} MB ({verdict} the {RSS_TARGET_MB:.0f} MB target), fitted "
        f"{slope:+.2f} MB per audio hour, {len(out['rss'])} samples"
    )
    print(
        f"blocks in {c.blocks_in}, dropped {c.blocks_dropped}, queue high-water "
        f"{c.queue_high_water} of 64; hops {c.hops}; twists {c.twists_published} "
        f"({c.zero_twists} zero); end {c.end_reason}; errors {c.errors or 'none'}"
    )
    return 0


def register(benches: argparse._SubParsersAction) -> None:
    parser = benches.add_parser("soak", help="hours of audio through the runner: RSS, drops")
    parser.add_argument("--hours", type=positive_float, default=1.0, help="audio to process [h]")
    parser.add_argument("--loop-seconds", type=positive_float, default=30.0,
                        help="looped audio [s]")
    parser.add_argument(
        "--max-backlog", type=positive_int, default=8,
        help="source waits at this many queued blocks"
    )
    parser.add_argument("--calibrate-seconds", type=positive_float, default=20.0,
                        help="[s] of audio")
    parser.set_defaults(
        handler=lambda a: main(a.hours, a.loop_seconds, a.max_backlog, a.calibrate_seconds)
    )

"""The threaded runner: the only place with threads and queues.

capture thread:    source.read() -> bounded block queue (full: the oldest block is dropped
                   and counted, so audio is never blocked)
processing thread: queue -> pipeline.push(block) -> latest hop result, published at once; a
                   stage that raises ends the run (reason "pipeline_failed", the error kept;
                   the daemon's pipeline holds instead on an identification the audio
                   contradicts, ``ServicePipeline``).
                   Idle, it calls pipeline.warm() once warm_lead_s before the next block is
                   due (one block after the last one arrived; the pipeline recomputes only
                   if that block completes a hop): a hop that comes after 30 ms
                   of idling finds its code and data out of the caches and costs ~2x (see
                   ``aural-servo bench daemon``); the warm-up recomputes the last hop, changing
                   nothing, outside the queue's lock (capture never waits for it)
caller's thread:   publishes the twist at a fixed rate, zeros included, and at least once a
                   period however the hops bunch, so that a base's command timeout never
                   fires while the service is healthy; a zero twist
                   audio_timeout_s after the last hop when no other came (it wakes for that
                   deadline, not at the next tick); a zero twist and a last status on stop.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from service.errors import AuralServoError
from service.messages import AudioBlock, Twist2D
from service.pipeline.supervisor import HoldReason, SupervisorConfig
from service.sources.alsa import DeviceLostError
from service.sources.base import SourceStats

FAILED_REASONS = (HoldReason.PIPELINE_FAILED.value, HoldReason.SOURCE_FAILED.value)
JOIN_TIMEOUT_S = 2.0  # on stop, the capture and processing threads get this long together [s]
MAX_WARM_OVERRUNS = 5  # warm-ups are turned off past this many overruns (and 10 % of them)
log = logging.getLogger("aural_servo.runner")


class HopResultLike(Protocol):
    twist: Twist2D

    def status(self) -> dict[str, Any]: ...


class BlockPipeline(Protocol):
    def push(self, block: AudioBlock) -> list[Any]: ...

    def warm(self, next_block_frames: int) -> bool: ...


class BlockSource(Protocol):
    """What the runner reads; a source with a ``stats`` property (``SourceStats``: every
    ``FrameSource``) has its counters in the status too."""

    def read(self) -> AudioBlock | None: ...


@dataclass
class RunnerCounters:
    """Counters of one run, read by the status publisher and the final report."""

    blocks_in: int = 0
    blocks_dropped: int = 0
    hops: int = 0
    queue_high_water: int = 0
    twists_published: int = 0
    zero_twists: int = 0
    processing_s: float = 0.0
    warm_ups: int = 0
    warm_s: float = 0.0
    warm_overruns: int = 0  # warm-ups that a block arrived during, or longer than the lead
    warm_error: str = ""  # why warm-ups were turned off ("" while they run)
    audio_s: float = 0.0
    end_reason: str = ""
    device_losses: int = 0
    last_source_error: str = ""
    errors: list[str] = field(default_factory=list)
    refused: str = ""  # why the identification was refused (the pipeline held for it)

    @property
    def realtime_factor(self) -> float:
        """Seconds of audio processed per second of processing."""
        return self.audio_s / self.processing_s if self.processing_s > 0 else 0.0


class PipelineRunner:
    """Runs ``pipeline`` on ``source`` in threads; ``publish_twist`` / ``publish_status`` are
    called from the caller's thread only."""

    def __init__(
        self,
        source: BlockSource,
        pipeline: BlockPipeline,
        publish_twist: Callable[[Twist2D], None],
        publish_status: Callable[[dict[str, Any]], None] | None,
        supervisor: SupervisorConfig,
        queue_blocks: int = 64,
        status_every: int = 4,
        on_sent: Callable[[Any | None], None] | None = None,
    ) -> None:
        self._source = source
        self._pipeline = pipeline
        self._publish_twist = publish_twist
        self._publish_status = publish_status
        self._config = supervisor
        self._queue: collections.deque[AudioBlock] = collections.deque()
        self._queue_blocks = queue_blocks
        self._status_every = status_every
        self._ready = threading.Condition()
        self._source_done = threading.Event()
        self._done = threading.Event()
        self._send_lock = threading.Lock()
        self._closed = False  # the final zero went out: nothing is published after it
        self._last_sent = -math.inf
        self._on_sent = on_sent
        # (arrival of the block completing the latest hop [time.monotonic() s], its result):
        # staleness is judged from the audio's arrival, not from when the hop was computed
        self._latest: tuple[float, Any] | None = None
        self._device_lost = False  # between a DeviceLostError and the next block
        self._next_due: float | None = None  # monotonic time the next block should arrive
        self._warmed_for: float | None = None  # the _next_due that was warmed for (or skipped)
        self._next_frames = 0  # frames of the last block in, as many expected in the next
        self._stale: tuple[float, Any] | None = None  # latest hop whose staleness was handled
        self.counters = RunnerCounters()

    @property
    def queue_depth(self) -> int:
        """Blocks waiting for the processing thread right now."""
        return len(self._queue)

    def _capture(self) -> None:
        try:
            while not self._done.is_set():
                try:
                    block = self._source.read()
                except DeviceLostError as exc:  # the source reopens itself, with backoff
                    self.counters.last_source_error = str(exc)  # before the count: the log
                    if not self._device_lost:  # one loss per outage, however many retries
                        self.counters.device_losses += 1
                    self._device_lost = True  # the robot holds from the next tick
                    continue
                if block is None:
                    self.counters.end_reason = HoldReason.END_OF_STREAM.value
                    break
                if self._device_lost:  # audio is back: the loss is over
                    self._device_lost = False
                    self.counters.last_source_error = ""
                self._enqueue(block)
        except AuralServoError as exc:
            self.counters.end_reason = HoldReason.SOURCE_FAILED.value
            self.counters.errors.append(str(exc))
        finally:
            self._source_done.set()
            with self._ready:
                self._ready.notify()

    def _enqueue(self, block: AudioBlock) -> None:
        with self._ready:
            if len(self._queue) >= self._queue_blocks:
                self._queue.popleft()
                self.counters.blocks_dropped += 1
            self._queue.append(block)
            self._next_due = block.wall_time + block.n_frames / block.sample_rate
            self._next_frames = block.n_frames
            self.counters.blocks_in += 1
            self.counters.queue_high_water = max(self.counters.queue_high_water, len(self._queue))
            self._ready.notify()

    def _process(self) -> None:
        """Drain the queue through the pipeline. A stage that raises ends the run (the caller's
        thread then sends the final zero twist): a project error is recorded as the reason,
        anything else is recorded and re-raised so that its traceback is not lost."""
        try:
            while (block := self._next_block()) is not None:
                self._push(block)
        except AuralServoError as exc:
            self._fail(str(exc))
        except Exception as exc:
            self._fail(f"{type(exc).__name__}: {exc}")
            raise
        finally:
            self._done.set()

    def _next_block(self) -> AudioBlock | None:
        """The oldest queued block, None once the source has ended and the queue is empty;
        while waiting, the warm-up when it is due (run outside the lock)."""
        while True:
            with self._ready:
                while not self._queue and not self._source_done.is_set():
                    wait = self._until_warm_up()
                    if wait <= 0.0:
                        break
                    self._ready.wait(min(wait, 0.1))
                else:
                    return self._queue.popleft() if self._queue else None
                due = self._next_due
            self._warm_up(due)

    def _until_warm_up(self) -> float:
        """Seconds until the warm-up for the next block is due (inf: none pending)."""
        due, lead = self._next_due, self._config.warm_lead_s
        if due is None or lead <= 0.0 or due == self._warmed_for or self.counters.warm_error:
            return math.inf
        return due - lead - time.monotonic()

    def _warm_up(self, due: float | None) -> None:
        """One warm-up. One that raises, or overruns too often (a block arrived during it, or
        it took longer than the lead: it delays the hops it should speed up), turns warm-ups
        off for the run, with the reason in the counters and one warning (it only saves time:
        it must never stop or slow the robot)."""
        self._warmed_for = due
        lead = self._config.warm_lead_s
        if due is None or due - time.monotonic() < 0.5 * lead:
            return  # woken too late: a warm-up now would delay the block it is meant for
        started = time.perf_counter()
        try:
            warmed = self._pipeline.warm(self._next_frames)  # only before a hop's last block
        except Exception as exc:  # any failure: warm-ups off, the hops go on
            self._stop_warming(f"{type(exc).__name__}: {exc}")
            return
        if not warmed:
            return
        took = time.perf_counter() - started
        c = self.counters
        c.warm_s += took
        c.warm_ups += 1
        if self._queue or took > lead:
            c.warm_overruns += 1
            if c.warm_overruns > MAX_WARM_OVERRUNS and c.warm_overruns > 0.1 * c.warm_ups:
                self._stop_warming(f"{c.warm_overruns} of {c.warm_ups} warm-ups overran")

    def _stop_warming(self, reason: str) -> None:
        self.counters.warm_error = reason  # non-empty: no more warm-ups this run
        log.warning("cache warm-up turned off: %s", reason)

    def _push(self, block: AudioBlock) -> None:
        started = time.perf_counter()
        results = self._pipeline.push(block)
        self.counters.processing_s += time.perf_counter() - started
        self.counters.audio_s += block.n_frames / block.sample_rate
        if results:
            self.counters.hops += len(results)
            self._latest = (block.wall_time, results[-1])
            twist, result = self._current_twist(time.monotonic())
            self._send(twist, result)  # at once: no thread hand-off

    def _fail(self, error: str) -> None:
        self.counters.end_reason = HoldReason.PIPELINE_FAILED.value
        self.counters.errors.append(error)

    def _wait_s(self, next_tick: float, period: float) -> float:
        """Until the next tick, one period after the last twist sent, or the latest hop going
        stale, whichever comes first: twists come at least once a period however the hops
        bunch (a heartbeat only at the ticks let gaps grow to ~2 periods with hops in bursts),
        and the zero twist goes out audio_timeout_s after the last hop's audio, not up to a
        tick later."""
        wake = next_tick
        if math.isfinite(self._last_sent):
            wake = min(wake, self._last_sent + period)
        latest = self._latest
        if latest is not None and latest is not self._stale:
            wake = min(wake, latest[0] + self._config.audio_timeout_s + 1e-3)
        return max(0.0, wake - time.monotonic())

    def _current_twist(self, now: float) -> tuple[Twist2D, Any | None]:
        """The latest hop's twist and result, or a zero twist and None when there is no hop,
        its audio arrived more than audio_timeout_s ago (a backlog's hops included), or the
        capture device is lost."""
        latest = self._latest
        if latest is None or self._device_lost or now - latest[0] > self._config.audio_timeout_s:
            return Twist2D.zero(now), None
        return latest[1].twist, latest[1]

    def run(
        self, stop: threading.Event, on_tick: Callable[[Any | None], None] | None = None
    ) -> RunnerCounters:
        """Run until ``stop`` is set or the source ends; always ends with a zero twist."""
        threads = [
            threading.Thread(target=self._capture, name="aural-capture", daemon=True),
            threading.Thread(target=self._process, name="aural-process", daemon=True),
        ]
        for thread in threads:
            thread.start()
        period = 1.0 / self._config.publish_rate_hz
        tick, next_tick = 0, time.monotonic() + period
        try:
            while not stop.wait(self._wait_s(next_tick, period)) and not self._done.is_set():
                now = time.monotonic()
                twist, result = self._current_twist(now)
                if result is None:
                    self._stale = self._latest  # its deadline is handled: no more early wakes
                if now < next_tick:  # woken at the audio deadline (the zero goes out at once)
                    if result is None or now - self._last_sent >= 0.99 * period:
                        self._send(twist, result)  # or a period after the last twist
                    continue
                next_tick = max(next_tick + period, now)
                if now - self._last_sent >= 0.9 * period or result is None:
                    self._send(twist, result)  # heartbeat, or zero when the audio stalled
                if self._publish_status is not None and tick % self._status_every == 0:
                    self._send_status(result)
                if on_tick is not None:
                    on_tick(result)
                tick += 1
        finally:
            self._done.set()
            # the last twist of the run: the processing thread may still finish a hop after
            # this (it is joined below), and its twist must not follow the zero
            self._send(Twist2D.zero(time.monotonic()), None, final=True)
            deadline = time.monotonic() + JOIN_TIMEOUT_S  # one bound for both threads
            for thread in threads:
                thread.join(max(0.0, deadline - time.monotonic()))
            if not self.counters.end_reason:
                self.counters.end_reason = HoldReason.STOPPED.value
            if self._publish_status is not None:
                self._send_status(None)  # the last status says why the run ended
        return self.counters

    def _send(self, twist: Twist2D, result: Any | None, final: bool = False) -> None:
        """Publish one twist (from the processing or the caller's thread, serialised); none
        after the ``final`` one (the run's closing zero)."""
        if not twist.is_finite():  # the servo stage never makes one; belt and braces
            twist = Twist2D.zero(twist.stamp)
        with self._send_lock:
            if self._closed:
                return
            self._closed = final
            self._publish_twist(twist)
            self._last_sent = time.monotonic()
            self.counters.twists_published += 1
            if not any(twist.as_array()):
                self.counters.zero_twists += 1
            if self._on_sent is not None:
                self._on_sent(result)

    def _send_status(self, result: Any | None) -> None:
        try:
            self._publish_status(self.status(result))  # type: ignore[misc]
        except AuralServoError as exc:  # a status that cannot go out must not stop the robot
            self.counters.errors.append(f"status: {exc}")

    def status(self, result: Any | None) -> dict[str, Any]:
        c = self.counters
        if result is None and self._done.is_set() and c.end_reason:  # the run has ended
            failed = c.end_reason in FAILED_REASONS
            status: dict[str, Any] = {
                "state": "fault" if failed else "hold",
                "reason": c.end_reason,
                "detail": c.errors[-1] if c.errors else c.last_source_error,
            }
        elif result is None:  # no fresh hop: the audio stalled or has not started
            status = {
                "state": "hold",
                "reason": HoldReason.NO_AUDIO.value,
                "detail": c.last_source_error,
            }
        else:
            status = result.status()
        status["runner"] = {
            "blocks_in": c.blocks_in,
            "blocks_dropped": c.blocks_dropped,
            "hops": c.hops,
            "queue_high_water": c.queue_high_water,
            "realtime_factor": round(c.realtime_factor, 2),
            "device_losses": c.device_losses,
            "warm_ups": c.warm_ups,
            "warm_overruns": c.warm_overruns,
            "warm_error": c.warm_error,
        }
        stats = getattr(self._source, "stats", None)
        if isinstance(stats, SourceStats):  # the device's own: overflows, dropped frames ...
            status["source_stats"] = dataclasses.asdict(stats)
        return status

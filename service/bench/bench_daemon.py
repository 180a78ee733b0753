"""``aural-servo bench daemon``: hop-to-twist latency over Zenoh on loopback, and replay speed.

Latency: a paced simulated room feeds the threaded runner; each twist published on
``<ns>/cmd_vel`` is received by a subscriber session (through a router on 127.0.0.1); the
latency of a hop is (time received) - (time the block completing its analysis window arrived).
The analysis window itself (frame_length / rate) comes on top and is stated separately.
Replay: the synchronous pipeline over a rendered recording, as fast as possible, several times
in a row (``--replay-runs``): the median speed is printed, with the range.
Paced compute: the same blocks through a fresh synchronous pipeline three times: back to back,
with one hop of sleep before each push (what the daemon sees: a block every 32 ms), and paced
with the runner's warm-up (``pipeline.warm()`` warm_lead_s before each push), so that the cost
of a hop's data and code going cold between hops, and what the warm-up wins back, are printed
side by side.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf

from service.bus import BusConfig, SessionMode, StatusPublisher, TwistPublisher, open_session
from service.bus.keys import key_layout
from service.cli.common import positive_float, seconds_at_least
from service.config import IdentificationConfig, ServiceConfig
from service.errors import ConfigError
from service.home import HomeFile
from service.messages import Twist2D
from service.pipeline.build import build_pipeline, open_pipeline
from service.pipeline.runner import PipelineRunner, RunnerCounters
from service.replay import ReplaySummary, replay_config, replay_to
from service.scene import DEFAULT_SCENE
from service.sources import RoomConfig, SimSourceConfig, WavSourceConfig, make_source
from service.sources.level import LevelMeter

IDENTIFY_S = 1.0


def _free_port() -> int:
    """A free TCP port on 127.0.0.1 (``demo.free_port``, imported when used: the demo pulls the
    room simulation in, ~1.5 s that every command of the CLI would pay at its start)."""
    from service.demo import free_port

    return free_port()


def _config(port: int, realtime: bool) -> ServiceConfig:
    room = SimSourceConfig(
        room=RoomConfig(absorption=0.9),
        identification_s=IDENTIFY_S,
        realtime=realtime,
        block_size=512,
    )
    bus = BusConfig(mode=SessionMode.CLIENT, connect=(f"tcp/127.0.0.1:{port}",))
    return ServiceConfig(
        source=room, identification=IdentificationConfig(seconds_per_source=IDENTIFY_S), bus=bus
    )


def render_recording(config: ServiceConfig, path: Path, seconds: float) -> Path:
    """Write ``seconds`` of the simulated room (static at its start pose) to a float WAV."""
    chunks = []
    with make_source(config.source) as source:
        while (block := source.read()) is not None and block.start_time < seconds:
            chunks.append(block.samples)
    sf.write(path, np.concatenate(chunks), config.source.sample_rate, subtype="FLOAT")
    return path


def _paced_recording(
    seconds: float, folder: Path, port: int, warm_lead_s: float | None
) -> ServiceConfig:
    """The config of a rendered recording played at real time, with the bus on ``port``;
    ``warm_lead_s`` overrides the supervisor's (0: no warm-up)."""
    rendered = _config(port, realtime=False)
    if warm_lead_s is not None:
        supervisor = rendered.supervisor.model_copy(update={"warm_lead_s": warm_lead_s})
        rendered = rendered.model_copy(update={"supervisor": supervisor})
    wav = render_recording(rendered, folder / "latency.wav", 3 * IDENTIFY_S + seconds + 1.0)
    source = WavSourceConfig(path=wav, block_size=512, realtime=True)
    return rendered.model_copy(update={"source": source, "n_sources": 3})


@dataclass
class Latencies:
    """Per hop [s], from the arrival of the block completing its window: to the twist received
    (``received``), to the start of its put (``put``); ``lost`` twists put and never
    received."""

    received: list[float]
    put: list[float]
    lost: int

    @property
    def transport(self) -> list[float]:
        """Put started -> received [s] of each hop: the Zenoh leg."""
        return [got - put for got, put in zip(self.received, self.put, strict=True)]


@contextmanager
def _twist_link(bus: BusConfig, port: int) -> Iterator[tuple[Callable[[Twist2D], None],
                                                          list[float], list[float]]]:
    """A router on tcp/127.0.0.1:``port``, a subscriber session noting when each twist on
    ``<ns>/cmd_vel`` arrives, and a function putting a twist from a client session of ``bus``
    (matched to that subscriber) that notes when each put starts: yields (put, arrival times,
    put start times), time.monotonic() [s]. On leaving, up to 1 s for the twists still on their
    way. The start is taken before the put: the subscriber's callback may run before the put
    returns (the put releases the GIL)."""
    router = BusConfig(mode=SessionMode.ROUTER, listen=(f"tcp/127.0.0.1:{port}",))
    received: list[float] = []
    started: list[float] = []
    with open_session(router), open_session(bus) as listener:
        sub = listener.declare_subscriber(
            key_layout(bus).cmd_vel, lambda _s: received.append(time.monotonic())
        )
        with open_session(bus) as session, TwistPublisher(session, bus) as publisher:
            publisher.wait_for_matching(5.0)

            def publish(twist: Twist2D) -> None:
                started.append(time.monotonic())
                publisher.publish(twist)

            yield publish, received, started
            deadline = time.monotonic() + 1.0
            while len(received) < len(started) and time.monotonic() < deadline:
                time.sleep(0.01)
        sub.undeclare()


def measure_latency(
    seconds: float,
    folder: Path,
    home: HomeFile,
    warm_lead_s: float | None = None,
    port: int | None = None,
    status: bool = False,
) -> tuple[Latencies, RunnerCounters]:
    """The latencies of the first publication of every hop after identification, and the
    runner's counters. The audio is a recording paced at real time (a capture device's blocks
    cost nothing to produce; the room is rendered beforehand). The router listens on ``port``
    (None: a free one); with ``status`` the runner also publishes the daemon's status at every
    tick, from a session of its own (what ``aural-servo dashboard`` shows)."""
    port = _free_port() if port is None else port
    config = _paced_recording(seconds, folder, port, warm_lead_s)
    ticks: list[tuple[int, float, float]] = []  # (hop, arrival of its last block, put start)

    def on_sent(result) -> None:  # right after each put, in the thread that put (one at a time)
        hop = (result.tracks.sample_index, result.arrival_s) if result else (-1, -1.0)
        ticks.append((*hop, started[-1]))

    with _twist_link(config.bus, port) as (publish, received, started), \
            open_pipeline(config, home) as (source, pipeline), contextlib.ExitStack() as stack:
        publish_status, meter = None, LevelMeter(source)
        if status:
            from service.daemon import status_sender  # the room simulation: not at CLI start

            session = stack.enter_context(open_session(config.bus))
            publisher = stack.enter_context(StatusPublisher(session, config.bus))
            publish_status = status_sender(publisher.publish, meter, config, home)
        runner = PipelineRunner(meter, pipeline, publish, publish_status,
                                config.supervisor, status_every=1, on_sent=on_sent)
        stop = threading.Event()
        timer = threading.Timer(3 * IDENTIFY_S + seconds, stop.set)
        timer.start()
        counters = runner.run(stop)
        timer.cancel()
    latencies, puts = _first_publications(ticks, received)
    return Latencies(latencies, puts, max(0, len(ticks) - len(received))), counters


def _first_publications(
    ticks: list[tuple[int, float, float]], received: list[float]
) -> tuple[list[float], list[float]]:
    """(arrival -> received, arrival -> put start) [s] of each hop's first twist, identification
    skipped; the heartbeat's repeats and the final zero are left out."""
    latencies, puts, seen = [], [], set()
    for (key, arrival, put), got in zip(ticks, received, strict=False):
        if arrival > 0 and key not in seen:
            seen.add(key)
            latencies.append(got - arrival)
            puts.append(put - arrival)
    skip = int(3 * IDENTIFY_S / 0.032)
    return latencies[skip:], puts[skip:]


def measure_replay(
    seconds: float, folder: Path, home: HomeFile, runs: int = 1
) -> list[ReplaySummary]:
    """``runs`` replays of one rendered recording, one after the other (in this process, whose
    compiled functions are loaded). One replay of 60 s takes ~0.2 s, short enough for another
    tenant of the host to slow it by 10-30 %: the median of several says what the code does."""
    config = _config(_free_port(), realtime=False)
    path = render_recording(config, folder / "replay.wav", seconds)
    settings = replay_config(config, path, home, IDENTIFY_S)
    return [replay_to(settings, home, None) for _ in range(runs)]


def replay_line(replays: list[ReplaySummary]) -> str:
    """One line on the replays of one recording: the median speed (of an even count, the
    slower of the middle two), and the range if several."""
    ordered = sorted(replays, key=lambda r: r.speed)
    middle = ordered[(len(ordered) - 1) // 2]
    spread = "" if len(ordered) == 1 else \
        f"median of {len(ordered)} runs ({ordered[0].speed:.0f}-{ordered[-1].speed:.0f}x), "
    return (f"replay: {middle.audio_s:.1f} s of audio in {middle.wall_s:.2f} s = "
            f"{middle.speed:.0f}x real time, {spread}"
            f"+ {middle.setup_s * 1e3:.0f} ms of set-up")


def measure_paced_compute(
    seconds: float, folder: Path, home: HomeFile
) -> dict[str, list[float]]:
    """Per-push compute [s] of the synchronous pipeline, back to back and paced (a sleep of
    one block before each push), over the same rendered blocks (identification skipped)."""
    config = _config(_free_port(), realtime=False)
    path = render_recording(config, folder / "paced.wav", 3 * IDENTIFY_S + seconds)
    wav = config.model_copy(
        update={"source": WavSourceConfig(path=path, block_size=512), "n_sources": 3}
    )
    with make_source(wav.source) as source:
        blocks = list(iter(source.read, None))
    skip = int(3 * IDENTIFY_S * wav.source.sample_rate / 512)
    pause, lead = 512 / wav.source.sample_rate, wav.supervisor.warm_lead_s
    out: dict[str, list[float]] = {}
    for label, gap, warm in (
        ("back to back", 0.0, False), ("paced", pause, False), ("paced, warmed", pause, True)
    ):
        pipeline, costs = build_pipeline(wav, home), []
        for block in blocks:
            if warm:
                time.sleep(pause - lead)
                pipeline.warm(block.n_frames)
                time.sleep(max(0.0, lead - 0.5e-3))  # the warm-up takes ~0.5 ms of the lead
            elif gap:
                time.sleep(gap)
            started = time.perf_counter()
            pipeline.push(block)
            costs.append(time.perf_counter() - started)
        out[label] = costs[skip:]
    return out


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def main(seconds: float, replay_seconds: float, replay_runs: int = 5) -> None:
    if replay_runs < 1:
        raise ConfigError(f"--replay-runs must be at least 1, got {replay_runs}")
    # the room and its home are the same for the three measurements (teaching is not paced)
    from service.demo import teach_in_room

    home = teach_in_room(_config(_free_port(), realtime=False), DEFAULT_SCENE.home.to_pose())
    with tempfile.TemporaryDirectory() as tmp:
        runs = {
            label: measure_latency(seconds, Path(tmp), home, lead)
            for label, lead in (("warm-up on", None), ("warm-up off", 0.0))
        }
        replayed = measure_replay(replay_seconds, Path(tmp), home, replay_runs)
        paced = measure_paced_compute(min(seconds, 10.0), Path(tmp), home)
    window_ms = ServiceConfig().tdoa.gcc.frame_length / 16.0
    for label, (latencies, counters) in runs.items():
        print(
            f"hop -> twist received on <ns>/cmd_vel over Zenoh loopback, {label} "
            f"({counters.warm_ups} warm-ups, {counters.warm_overruns} overran), "
            f"{len(latencies.received)} hops:"
        )
        print(f"  {_spread(latencies.received)}, max {max(latencies.received) * 1e3:.2f} ms "
              f"(+ the {window_ms:.0f} ms analysis window); twists lost: {latencies.lost}")
        print(f"  of which block arrival -> twist put: {_spread(latencies.put)}")
        print(f"      and twist put -> received:       {_spread(latencies.transport)}")
    print(replay_line(replayed))
    print("one hop's compute (synchronous pipeline, same blocks), back to back vs paced:")
    for label, costs in paced.items():
        print(f"  {label:>13}: {_spread(costs)}")


def _spread(values: list[float]) -> str:
    """'median X ms, p99 Y ms' of ``values`` [s]."""
    median = statistics.median(values) if values else float("nan")
    return f"median {median * 1e3:.2f} ms, p99 {_percentile(values, 99) * 1e3:.2f} ms"


def register(benches: argparse._SubParsersAction) -> None:
    parser = benches.add_parser("daemon", help="hop-to-twist latency and replay speed")
    # the hops of the 3 s identification and a few more are left out of the latency: a
    # shorter run has none left (the median of nothing, after ~20 s of work)
    parser.add_argument("--seconds", type=seconds_at_least(1.0), default=20.0,
                        help="latency run length [s], at least 1")
    parser.add_argument("--replay-seconds", type=positive_float, default=60.0,
                        help="recording [s]")
    parser.add_argument("--replay-runs", type=int, default=5,
                        help="replays of the recording; the median speed is printed")
    parser.set_defaults(handler=lambda a: main(a.seconds, a.replay_seconds, a.replay_runs) or 0)

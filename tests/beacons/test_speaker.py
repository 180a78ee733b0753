"""``aural-servo speaker``: two speaker nodes (real processes) play into a real, real-time
clocked playback device (a PulseAudio null sink, ../shared/NOTES.md), whose monitor is
recorded. Beacon mode: the sound is the written beacons, looped, also while their Zenoh router
is away, and each node's liveliness token is on the loopback router while it plays (again once
the router is back) and gone after SIGTERM. Unknown-signal mode: the monitor, captured as the
service captures (``scheduled_identification`` on the live source), holds each node's noise in
its solo slot of the schedule the service published and not in the other's, both in the joint
part, nothing once the service's token is gone (its schedule still published), and a new
service's schedule is followed."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
import soundfile
import zenoh

from service.beacons.speaker import noise_loop
from service.bus import BusConfig, SessionMode, declare_liveliness, key_layout, open_session
from service.config import ServiceConfig, load_config
from service.messages import AudioBlock
from service.pipeline.schedule import IdentificationSchedule, SampleClock, scheduled_identification
from service.sources import FrameSource, make_source
from service.sources.alsa import rescan_devices
from tests.helpers.cli import aural, stop_daemon
from tests.helpers.net import endpoint, free_port

pytestmark = [pytest.mark.zenoh, pytest.mark.timeout(60)]

RATE = 16000
PERIOD = 2048
CAPTURE_S = 2.0  # analysed [s] ...
SETTLE_S = 0.5  # ... after this much, while the streams start [s]
# each code's plain correlation peak over its largest other lag, the two codes mixed [dB
# power]: 12.8 dB at worst over 200 random pairs of start phases; another code gives < 1 dB
PEAK_OVER_LAGS_DB = 10.0
MAIN_LOBE = 2  # lags within this of the peak belong to it [samples]
START_S = 30.0  # bound on a node's start (imports on a loaded 2-core host) [s]
RECONNECT_S = 10.0  # bound on a node's return to its router [s]

needs_pulseaudio = pytest.mark.skipif(
    not (shutil.which("pulseaudio") and shutil.which("parec") and shutil.which("pactl")),
    reason="needs the Debian packages pulseaudio and pulseaudio-utils",
)


@pytest.fixture
def pulse(tmp_path: Path) -> Iterator[dict[str, str]]:
    """A PulseAudio server with a mono 16 kHz null sink ``speakers``; the environment of its
    clients (ALSA PCM ``speaker`` plays into the sink). Stopped after the test, by pid."""
    home = tmp_path / "home"
    home.mkdir()
    (home / ".asoundrc").write_text('pcm.speaker { type pulse device "speakers" }\n'
                                    'pcm.speakermonitor { type pulse device "speakers.monitor" }\n')
    socket = tmp_path / "native"
    (tmp_path / "pa.conf").write_text(
        "load-module module-null-sink sink_name=speakers rate=16000 channels=1 format=s16le\n"
        f"load-module module-native-protocol-unix auth-anonymous=1 socket={socket}\n"
    )
    env = {**os.environ, "HOME": str(home), "XDG_RUNTIME_DIR": str(tmp_path),
           "PULSE_SERVER": f"unix:{socket}"}
    with (tmp_path / "pulseaudio.log").open("wb") as log:
        server = subprocess.Popen(
            ["pulseaudio", "-n", "-F", str(tmp_path / "pa.conf"), "--daemonize=no",
             "--exit-idle-time=-1", "--use-pid-file=no"], env=env, stdout=log, stderr=log)
    try:
        deadline = time.monotonic() + 10.0
        while subprocess.run(["pactl", "info"], env=env, capture_output=True).returncode:
            assert server.poll() is None, (tmp_path / "pulseaudio.log").read_text()
            assert time.monotonic() < deadline, "PulseAudio did not come up in 10 s"
            time.sleep(0.1)
        yield env
    finally:
        stop_daemon(server)


def record_monitor(env: dict[str, str], seconds: float) -> npt.NDArray[np.int16]:
    """(seconds * RATE,) int16 samples of the sink's monitor, recorded in real time."""
    wanted = round(seconds * RATE) * 2
    recorder = subprocess.Popen(
        ["parec", "--device=speakers.monitor", "--format=s16le", f"--rate={RATE}",
         "--channels=1", "--raw"], env=env, stdout=subprocess.PIPE)
    try:
        assert recorder.stdout is not None
        data = b""
        while len(data) < wanted and (chunk := recorder.stdout.read(wanted - len(data))):
            data += chunk
    finally:
        stop_daemon(recorder)
        if recorder.stdout is not None:
            recorder.stdout.close()
    return np.frombuffer(data, dtype=np.int16)


@contextmanager
def speakers_seen(session: zenoh.Session
                  ) -> Iterator[Callable[[list[str], zenoh.SampleKind, float], bool]]:
    """``seen(keys, kind, timeout_s)``: True once every key's latest liveliness sample on
    ``session`` is of ``kind`` (PUT: alive, DELETE: gone), False after ``timeout_s`` [s]."""
    latest: dict[str, zenoh.SampleKind] = {}
    changed = threading.Condition()

    def on_alive(sample: zenoh.Sample) -> None:
        with changed:
            latest[str(sample.key_expr)] = sample.kind
            changed.notify_all()

    def seen(keys: list[str], kind: zenoh.SampleKind, timeout_s: float) -> bool:
        with changed:
            return changed.wait_for(lambda: all(latest.get(k) == kind for k in keys), timeout_s)

    alive = key_layout(BusConfig()).alive_prefix + "/speaker/**"
    watcher = session.liveliness().declare_subscriber(alive, on_alive, history=True)
    try:
        yield seen
    finally:
        watcher.undeclare()


def circular_correlation(x: npt.NDArray[np.float64], code: npt.NDArray[np.float64]
                         ) -> npt.NDArray[np.float64]:
    """(PERIOD,) correlation of one period ``x`` with ``code`` at each circular lag."""
    return np.fft.irfft(np.fft.rfft(x) * np.conj(np.fft.rfft(code)), PERIOD)


@needs_pulseaudio
def test_two_speaker_nodes_play_their_beacons_and_announce_themselves(
        tmp_path: Path, pulse: dict[str, str]) -> None:
    port = free_port()
    config = tmp_path / "speakers.toml"
    config.write_text(
        'n_sources = 2\n[source]\ntype = "alsa"\n[beacons]\nenabled = true\n'
        f'[bus]\nconnect = ["{endpoint(port)}"]\nconnect_timeout_s = {START_S}\n'
    )
    written = aural("beacons", "--config", str(config), "--out", str(tmp_path / "wav"),
                    "--seconds", "0.1")
    assert written.returncode == 0, written.stderr
    codes = [soundfile.read(tmp_path / "wav" / f"source_{k}.wav", dtype="int16")[0][:PERIOD]
             .astype(np.float64) for k in (1, 2)]

    keys = [key_layout(BusConfig()).speaker_alive(k) for k in (1, 2)]
    assert keys == ["robot/alive/speaker/1", "robot/alive/speaker/2"]
    router = BusConfig(mode=SessionMode.ROUTER, listen=(endpoint(port),), connect=())
    nodes, logs = [], [tmp_path / f"speaker_{k}.log" for k in (1, 2)]
    try:
        for k, log in zip((1, 2), logs, strict=True):  # before their router: they play anyway
            with log.open("wb") as out:
                nodes.append(subprocess.Popen(
                    [sys.executable, "-m", "service", "speaker", "--config", str(config),
                     "--index", str(k), "--device", "speaker"],
                    env=pulse, stdout=out, stderr=subprocess.STDOUT))
        with open_session(router) as session, speakers_seen(session) as seen:
            assert seen(keys, zenoh.SampleKind.PUT, START_S), [log.read_text() for log in logs]
        # the router gone (and with it any service), the beacons play on
        captured = record_monitor(pulse, SETTLE_S + CAPTURE_S)[round(SETTLE_S * RATE):]
        with open_session(router) as session, speakers_seen(session) as seen:
            # the router back, the nodes are announced again
            assert seen(keys, zenoh.SampleKind.PUT, RECONNECT_S)
            for node in nodes:
                stop_daemon(node)
            assert seen(keys, zenoh.SampleKind.DELETE, 5.0)  # the tokens go with the nodes
    finally:
        for node in nodes:
            stop_daemon(node)
    for node, log in zip(nodes, logs, strict=True):
        assert node.returncode == 0, log.read_text()
        assert log.read_text().splitlines()[-1].endswith("underflows)")  # "... stopped (...)"

    assert captured.size == CAPTURE_S * RATE
    periods = captured[: captured.size // PERIOD * PERIOD].reshape(-1, PERIOD).astype(float)
    lags = []
    for code in codes:
        lag_per_period = []
        for period in periods:
            power = circular_correlation(period, code) ** 2
            lag = int(np.argmax(power))
            others = np.delete(power, [(lag + d) % PERIOD for d in range(-MAIN_LOBE,
                                                                          MAIN_LOBE + 1)])
            assert 10 * np.log10(power[lag] / others.max()) >= PEAK_OVER_LAGS_DB
            lag_per_period.append(lag)
        assert len(set(lag_per_period)) == 1  # looped: the same phase period after period
        lags.append(lag_per_period[0])
    # the sink mixes the two nodes at unity gain: the monitor is the two written periods,
    # each at its node's start phase, summed, sample for sample
    expected = sum(np.roll(code, lag) for code, lag in zip(codes, lags, strict=True))
    np.testing.assert_array_equal(periods, np.broadcast_to(expected, periods.shape))


SLOT_S, GAP_S, JOINT_S = 0.5, 0.15, 0.5  # the schedule's slots, their lead-in, the joint part [s]
# the noise of a node is heard within this of where the schedule puts it [s]: the mapping's
# error (its output latency compensated, the capture's estimated) is measured in milliseconds
TIMING_TOLERANCE_S = 0.05
PRESENT, ABSENT = 0.5, 0.2  # normalised correlation with a node's noise: heard / not heard
SILENT_WITHIN_S = 0.6  # the nodes are silent this long after the service's token goes [s]


def start_nodes(config: Path, env: dict[str, str], logs: list[Path]) -> list[subprocess.Popen]:
    """One ``aural-servo speaker`` process per log, index 1, 2 ..., playing into ``speaker``."""
    nodes = []
    for k, log in enumerate(logs, start=1):
        with log.open("wb") as out:
            nodes.append(subprocess.Popen(
                [sys.executable, "-m", "service", "speaker", "--config", str(config),
                 "--index", str(k), "--device", "speaker"],
                env=env, stdout=out, stderr=subprocess.STDOUT))
    return nodes


def read_seconds(source: FrameSource, seconds: float) -> npt.NDArray[np.float64]:
    """(seconds * RATE,) channel 0 of ``source``'s next blocks, from its next sample on."""
    wanted, pieces = round(seconds * RATE), []
    while sum(map(len, pieces)) < wanted:
        block = source.read()
        assert block is not None
        pieces.append(block.samples[:, 0].astype(np.float64))
    return np.concatenate(pieces)[:wanted]


def heard(captured: npt.NDArray[np.float64], loop: npt.NDArray[np.int16], a_s: float,
          b_s: float) -> tuple[float, float]:
    """(normalised correlation, delay [s]) of the node's noise ``loop`` in ``captured`` (schedule
    samples from 0) over [a_s, b_s) [s of the schedule], at the best lag within twice
    TIMING_TOLERANCE_S of the schedule's; delay > 0: heard later than scheduled."""
    a, b, reach = round(a_s * RATE), round(b_s * RATE), round(2 * TIMING_TOLERANCE_S * RATE)
    x = captured[a:b]
    ref = loop[np.arange(a - reach, b + reach) % loop.size].astype(np.float64)
    corr = np.correlate(ref, x, mode="valid")  # (2 reach + 1,): lag j - reach
    energy = np.convolve(ref ** 2, np.ones(x.size), mode="valid")
    score = corr / np.sqrt(np.maximum(energy, 1e-30) * max(float(x @ x), 1e-30))
    j = int(np.argmax(score))
    return float(score[j]), (reach - j) / RATE


def schedule_config(tmp_path: Path, port: int) -> tuple[Path, ServiceConfig]:
    path = tmp_path / "schedule.toml"
    path.write_text(
        # a generous stall watchdog: the nodes' start-up (seconds of imports on 2 cores) can
        # starve the PulseAudio server past the default 0.5 s; the test is of the schedule
        'n_sources = 2\n[source]\ntype = "alsa"\ndevice = "speakermonitor"\n'
        "stall_timeout_s = 5.0\n"
        f"[identification]\nseconds_per_source = {SLOT_S}\ngap_s = {GAP_S}\n"
        f'speakers = "bus"\nspeakers_timeout_s = {START_S}\n'
        f'[bus]\nconnect = ["{endpoint(port)}"]\nconnect_timeout_s = {START_S}\n'
    )
    return path, load_config(path)


@needs_pulseaudio
def test_speaker_nodes_play_the_schedule_the_service_publishes(
        tmp_path: Path, pulse: dict[str, str], monkeypatch: pytest.MonkeyPatch) -> None:
    port = free_port()
    path, config = schedule_config(tmp_path, port)
    loops = [noise_loop(config, k) for k in (1, 2)]
    for name in ("HOME", "XDG_RUNTIME_DIR", "PULSE_SERVER"):  # this process captures too
        monkeypatch.setenv(name, pulse[name])
    rescan_devices()
    router = BusConfig(mode=SessionMode.ROUTER, listen=(endpoint(port),), connect=())
    logs = [tmp_path / f"speaker_{k}.log" for k in (1, 2)]
    nodes = start_nodes(path, pulse, logs)
    try:
        with open_session(router) as session, make_source(config.source) as capture:
            with scheduled_identification(config, capture, session) as source:
                # the daemon's token, declared once the schedule is out (check_alone)
                service = declare_liveliness(session, key_layout(config.bus).service_alive)
                first = read_seconds(source, 2 * SLOT_S + JOINT_S)
                service.undeclare()  # the service is lost, its schedule not withdrawn
                after = read_seconds(source, SILENT_WITHIN_S + 0.4)
            # a new service: it announces itself and publishes its own schedule
            with scheduled_identification(config, capture, session, announce=True) as source:
                again = read_seconds(source, SLOT_S)
        for node in nodes:
            stop_daemon(node)
    finally:
        for node in nodes:
            stop_daemon(node)
    out = [log.read_text() for log in logs]
    for node, text in zip(nodes, out, strict=True):
        assert node.returncode == 0, text
        assert text.count("following schedule") == 2 and "silent (the service" in text, text

    margin = TIMING_TOLERANCE_S
    delays = []
    for p, (mine, other) in enumerate([(0, 1), (1, 0)]):  # solo slot p: node p + 1 alone
        a, b = p * SLOT_S + GAP_S + margin, (p + 1) * SLOT_S - margin
        score, delay = heard(first, loops[mine], a, b)
        assert score >= PRESENT, (p, score, out)
        assert heard(first, loops[other], a, b)[0] <= ABSENT, p
        delays.append(delay)
        silent_gap = first[round((p * SLOT_S + margin) * RATE):
                           round((p * SLOT_S + GAP_S - margin) * RATE)]
        assert np.sqrt(np.mean(silent_gap ** 2)) < 1e-3, p  # the slot's lead-in is silent
    joint = 2 * SLOT_S + margin, 2 * SLOT_S + JOINT_S - margin
    for loop in loops:
        score, delay = heard(first, loop, *joint)
        assert score >= PRESENT / np.sqrt(2), score  # two equal noises: 1 / sqrt(2) each
        delays.append(delay)
    timing = f"noise heard {', '.join(f'{d * 1e3:+.1f}' for d in delays)} ms after the schedule"
    print(timing)
    assert max(map(abs, delays)) <= TIMING_TOLERANCE_S, timing
    assert np.max(np.abs(after[round(SILENT_WITHIN_S * RATE):])) == 0.0  # the nodes are silent
    score, _ = heard(again, loops[0], GAP_S + margin, SLOT_S - margin)  # the next schedule
    assert score >= PRESENT and heard(again, loops[1], GAP_S + margin, SLOT_S - margin)[0] <= ABSENT


def test_the_wall_clock_maps_onto_the_capture_sample_clock() -> None:
    """Blocks delivered late (queued before being read) bound the mapping from one side: the
    one read the soonest gives it to a sample, whatever the others' delays."""
    rng = np.random.default_rng(3)
    origin_ns = 1_767_000_000_000_000_000  # UNIX time of sample 0 [ns]
    clock, first = SampleClock(RATE), 5000
    for i in range(40):
        n = int(rng.integers(160, 1024))
        captured_ns = origin_ns + (first + n) * 1e9 / RATE  # its last sample
        delay_s = 0.0 if i == 17 else float(rng.exponential(0.02))
        block = AudioBlock(np.zeros((n, 2), np.float32), first, RATE, 0.0)
        clock.observe(block, round(captured_ns + delay_s * 1e9))
        first += n + (int(rng.integers(1, 500)) if i == 30 else 0)  # frames lost: a gap
    for index in (0, 5000, 123_456, 10**8):
        assert abs(clock.sample_at(round(origin_ns + index * 1e9 / RATE)) - index) <= 1


def test_a_source_plays_its_solo_slot_after_the_gap_then_the_joint_part() -> None:
    schedule = IdentificationSchedule.starting(10**18, 0.5, 0.1, (1, 2, 3))
    assert IdentificationSchedule.from_json(schedule.to_json()) == schedule
    assert schedule.joint_start_ns == 10**18 + 1_500_000_000
    assert schedule.on_intervals(2, RATE) == ((9600, 16000), (24000, None))
    assert IdentificationSchedule.starting(0, 0.5, 0.1, ()).on_intervals(2, RATE) == ((0, None),)


@pytest.mark.parametrize(("toml", "argv", "message"), [
    ("[beacons]\nenabled = true\n", ["--index", "4"],
     "--index 4: this configuration has 3 sources (1 .. 3)"),
    ("[beacons]\nenabled = true\n", ["--index", "1", "--device", "no such device"],
     "playback device 'no such device': "),
])
def test_a_mistake_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                          toml: str, argv: list[str], message: str) -> None:
    from service.cli import main

    config = tmp_path / "speaker.toml"
    config.write_text(toml)
    assert main(["speaker", "--config", str(config), *argv]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert err.startswith("aural-servo speaker: error: ") and message in err


def test_a_wait_for_missing_speakers_names_them_in_one_line() -> None:
    from service.errors import BusError
    from service.pipeline.schedule import wait_for_speakers

    port = free_port()
    router = BusConfig(mode=SessionMode.ROUTER, listen=(endpoint(port),), connect=())
    with open_session(router) as session:
        token = session.liveliness().declare_token(key_layout(router).speaker_alive(2))
        with pytest.raises(BusError) as caught:
            wait_for_speakers(session, router, 3, 0.3)
        with pytest.raises(BusError) as one:
            wait_for_speakers(session, router, 2, 0.3)
        token.undeclare()
    message = str(caught.value)
    assert message.startswith("speakers 1, 3 of 3 did not announce themselves in 0.3 s")
    assert "\n" not in message
    assert str(one.value).startswith("speaker 1 of 2 did not announce itself in 0.3 s")


def test_speakers_on_the_bus_need_a_live_capture(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from service.cli import main

    config = tmp_path / "teach.toml"
    config.write_text('[identification]\nspeakers = "bus"\n')  # the simulated room
    assert main(["teach", "--config", str(config), "--out", str(tmp_path / "home.json")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert "identification.speakers = 'bus' times the speaker nodes against a live capture " \
           "(source.type = 'alsa'), not 'sim'" in err


@pytest.mark.parametrize(("change", "message"), [
    ({"slot_s": float("nan")}, "slot_s nan not in (0, 3600]"),
    ({"slot_s": -0.5}, "slot_s -0.5 not in (0, 3600]"),
    ({"gap_s": 0.5}, "gap_s 0.5 not in [0, slot_s)"),
    ({"order": [1, 0]}, "order [1, 0]: sources are 1-based"),
    ({"joint_start_unix_ns": 10**18}, "is not where the slots end"),
    ({"start_unix_ns": float("inf")}, "malformed identification schedule: "),
    ({"schema": "other"}, "schema 'other'"),
])
def test_a_malformed_schedule_is_one_line_and_not_played(change: dict[str, object],
                                                          message: str) -> None:
    import json

    from service.errors import BusError

    good = json.loads(IdentificationSchedule.starting(10**18, 0.5, 0.1, (1, 2)).to_json())
    with pytest.raises(BusError) as caught:
        IdentificationSchedule.from_json(json.dumps({**good, **change}).encode())
    assert message in str(caught.value) and "\n" not in str(caught.value)


def stereo_file(tmp_path: Path, seconds: float) -> FrameSource:
    """A stereo WAV source of ``seconds`` [s] of noise at RATE, read as fast as asked."""
    from service.sources import WavSourceConfig

    path = tmp_path / "capture.wav"
    noise = np.random.default_rng(5).normal(0.0, 0.1, (round(seconds * RATE), 2))
    soundfile.write(path, noise, RATE, subtype="PCM_16")
    return make_source(WavSourceConfig(path=path, sample_rate=RATE, realtime=False))


def test_a_capture_first_read_after_the_schedule_start_is_one_error_line(tmp_path: Path) -> None:
    """Read at once, a block's samples end when it is read: a start this long before the
    first read is this late, less the block."""
    from service.errors import SourceError
    from service.pipeline.schedule import ScheduledStart

    with stereo_file(tmp_path, 1.0) as capture:
        block_s = capture.block_size / RATE
        late = ScheduledStart(capture, time.time_ns() - round((block_s + 0.1) * 1e9), 0.5)
        block = late.read()  # within the tolerance: from the first sample read
        assert block is not None and block.first_sample == 0
        assert block.n_frames == capture.block_size
    with stereo_file(tmp_path, 1.0) as capture:
        too_late = ScheduledStart(capture, time.time_ns() - round((block_s + 0.6) * 1e9), 0.5)
        with pytest.raises(SourceError) as caught:
            too_late.read()
    message = str(caught.value)
    assert "after the identification schedule's start (at most 500 ms)" in message
    assert "\n" not in message


def test_a_second_service_on_the_bus_is_refused() -> None:
    from service.errors import BusError
    from service.pipeline.schedule import SchedulePublisher

    router = BusConfig(mode=SessionMode.ROUTER, listen=(endpoint(free_port()),), connect=())
    with open_session(router) as session:
        first = SchedulePublisher(session, router)
        first.check_alone()  # no other service: answers nothing
        first.publish(IdentificationSchedule.starting(time.time_ns(), 0.5, 0.1, (1, 2)))
        second = SchedulePublisher(session, router)
        with pytest.raises(BusError) as caught:
            second.check_alone()
        second.close()
        first.close()
        token = declare_liveliness(session, key_layout(router).service_alive)
        third = SchedulePublisher(session, router)
        with pytest.raises(BusError) as alive:
            third.check_alone()  # no schedule yet, but a service is announced
        third.close()
        token.undeclare()
    assert str(caught.value) == ("another service's identification schedule is on "
                                 "robot/identification/schedule: one service per [bus] "
                                 "namespace can time the speaker nodes")
    assert str(alive.value) == ("another service is alive on this bus (robot/alive/service): "
                                "one service per [bus] namespace can time the speaker nodes")


def test_a_speaker_whose_clock_disagrees_says_so() -> None:
    from service.cli.cmd_speaker import schedule_lines

    now = 10**18
    schedule = IdentificationSchedule.starting(now + 10**9, 0.5, 0.1, (1, 2))
    assert schedule_lines(schedule, 2, now) == (
        f"speaker 2: following schedule {schedule.schedule_id}: solo slot 2 of 2, then all "
        "together, 1.00 s from now")
    behind = schedule_lines(schedule, 2, now - 3 * 10**9).splitlines()
    assert behind[1] == ("speaker 2: WARNING this machine's clock is at least 3.0 s behind "
                         "the service's: it plays the schedule that much late (keep the "
                         "machines' clocks in step, e.g. with NTP)")
    ahead = schedule_lines(schedule, 2, now + 2 * 10**9, published=True).splitlines()
    assert ahead[1] == ("speaker 2: WARNING this machine's clock is at least 2.0 s ahead of "
                        "the service's: it plays the schedule that much early (keep the "
                        "machines' clocks in step, e.g. with NTP)")
    # a query's answer may be under way: no warning; nor for one just published on time
    assert len(schedule_lines(schedule, 2, now + 2 * 10**9).splitlines()) == 1
    assert len(schedule_lines(schedule, 2, now + 5 * 10**7, published=True).splitlines()) == 1
    assert schedule_lines(None, 2, now).endswith("silent (the service withdrew its schedule "
                                                 "or went away)")


def test_teach_checks_the_layout_before_it_waits_for_the_speakers(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from service.cli import main

    config = tmp_path / "teach.toml"  # 2 sources for a holonomic base; no router, no device
    config.write_text('n_sources = 2\n[source]\ntype = "alsa"\ndevice = "no such device"\n'
                      '[identification]\nspeakers = "bus"\n')
    assert main(["teach", "--config", str(config), "--out", str(tmp_path / "home.json")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1
    assert "2 sources cannot home the base's 3 DOF" in err

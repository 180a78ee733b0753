"""``aural-servo speaker``: two speaker nodes (real processes) play into a real, real-time
clocked playback device (a PulseAudio null sink, ../shared/NOTES.md), whose monitor is
recorded: the sound is the written beacons, looped, also while their Zenoh router is away,
and each node's liveliness token is on the loopback router while it plays (again once the
router is back) and gone after SIGTERM."""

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

from service.bus import BusConfig, SessionMode, key_layout, open_session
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
    (home / ".asoundrc").write_text('pcm.speaker { type pulse device "speakers" }\n')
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


@pytest.mark.parametrize(("toml", "argv", "message"), [
    ("[beacons]\nenabled = true\n", ["--index", "4"],
     "--index 4: this configuration has 3 sources (1 .. 3)"),
    ("", ["--index", "1"], "[beacons] enabled is false: a speaker node plays beacons only"),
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

"""A real-time clocked sound server for tests: a PulseAudio server of the test's own.

``PulseServer`` starts ``pulseaudio`` in a temporary directory with a stereo capture source
fed from a pipe (``module-pipe-source``: the test writes s16le frames into ``mic_fifo``, the
server clocks them out like a sound card), a mono null sink ``speakers`` (its monitor records
what is played) and a native socket for clients only. ``env`` is the environment of its
clients: HOME with an ``.asoundrc`` defining the ALSA PCMs ``testmic`` (the pipe's source),
``speaker`` and ``speakermonitor`` through ALSA's pulse plugin, and PULSE_SERVER on the
socket, so PortAudio -> ALSA -> PulseAudio works without a sound card (../shared/NOTES.md).
Stopped with ``stop`` (by pid). Needs the Debian packages pulseaudio, pulseaudio-utils and
libasound2-plugins (``HAVE_PULSE``, ``NO_PULSE_REASON``).
"""

from __future__ import annotations

import ctypes.util
import glob
import os
import shutil
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt

RATE = 16000  # [Hz], the source's and the sink's unless given
START_TIMEOUT_S = 10.0  # bound on the server's start (a loaded 2-core host) [s]


def _have_pulse_plugin() -> bool:
    """ALSA's pulse PCM plugin (Debian libasound2-plugins) is installed."""
    return bool(glob.glob("/usr/lib/*/alsa-lib/libasound_module_pcm_pulse.so")
                or glob.glob("/usr/lib/alsa-lib/libasound_module_pcm_pulse.so"))


HAVE_PULSE = bool(shutil.which("pulseaudio") and shutil.which("pactl")
                  and ctypes.util.find_library("portaudio") and _have_pulse_plugin())
NO_PULSE_REASON = ("needs the Debian packages pulseaudio, pulseaudio-utils, libasound2-plugins "
                   "and libportaudio2")

ASOUNDRC = (
    'pcm.testmic { type pulse device "testmic" }\n'
    'pcm.speaker { type pulse device "speakers" }\n'
    'pcm.speakermonitor { type pulse device "speakers.monitor" }\n'
)


class PulseServer:
    """A PulseAudio server under ``root`` (a fresh directory); see the module docstring.

    rate : the sample rate of the source and the sink [Hz].
    mic_fifo : the pipe the capture source ``testmic`` reads (2 channels, s16le, ``rate``).
    env : the environment of its clients (HOME, XDG_RUNTIME_DIR, PULSE_SERVER).
    """

    def __init__(self, root: Path, rate: int = RATE) -> None:
        self.root, self.rate = root, rate
        home = root / "home"
        home.mkdir(parents=True)
        (home / ".asoundrc").write_text(ASOUNDRC)
        self.mic_fifo = root / "mic.fifo"
        socket = root / "native"
        (root / "pa.conf").write_text(
            f"load-module module-pipe-source source_name=testmic file={self.mic_fifo} "
            f"format=s16le rate={rate} channels=2\n"
            f"load-module module-null-sink sink_name=speakers rate={rate} channels=1 "
            "format=s16le\n"
            f"load-module module-native-protocol-unix auth-anonymous=1 socket={socket}\n"
        )
        self.env = {**os.environ, "HOME": str(home), "XDG_RUNTIME_DIR": str(root),
                    "PULSE_SERVER": f"unix:{socket}"}
        self.log = root / "pulseaudio.log"
        with self.log.open("wb") as out:
            self.process = subprocess.Popen(
                ["pulseaudio", "-n", "-F", str(root / "pa.conf"), "--daemonize=no",
                 "--exit-idle-time=-1", "--use-pid-file=no"],
                env=self.env, stdout=out, stderr=subprocess.STDOUT)
        try:
            self._wait_up()
        except BaseException:
            self.stop()
            raise

    def _wait_up(self) -> None:
        deadline = time.monotonic() + START_TIMEOUT_S
        while subprocess.run(["pactl", "info"], env=self.env, capture_output=True).returncode:
            if self.process.poll() is not None:
                raise RuntimeError(f"pulseaudio exited: {self.log.read_text()}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"PulseAudio did not come up in {START_TIMEOUT_S:g} s")
            time.sleep(0.1)

    def stop(self) -> None:
        """SIGTERM to the server (ours, by pid), SIGKILL if it does not exit in 10 s."""
        if self.process.poll() is None:
            self.process.terminate()
        try:
            self.process.wait(10.0)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()


class RecordStreams(threading.Thread):
    """Follows the server's record streams (``pactl subscribe``, run by pid): ``settled(age_s)``
    is True once a record stream has stayed connected for ``age_s`` [s] with no other one
    opened or closed meanwhile. A client opening a capture device through PortAudio opens and
    closes it a few times (device probes, ``check_input_settings``) before the stream it
    records from; those last a few ms."""

    def __init__(self, server: PulseServer) -> None:
        super().__init__(daemon=True, name="pulse-record-streams")
        self._events = subprocess.Popen(["pactl", "subscribe"], env=server.env, text=True,
                                        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        self._lock = threading.Lock()
        self._live: set[str] = set()
        self._changed = time.monotonic()  # when a record stream last came or went

    def run(self) -> None:
        assert self._events.stdout is not None
        for line in self._events.stdout:  # "Event 'new' on source-output #3"
            if " on source-output #" not in line:
                continue
            stream = line.rsplit("#", 1)[1].strip()
            with self._lock:
                if line.startswith("Event 'new'"):
                    self._live.add(stream)
                elif line.startswith("Event 'remove'"):
                    self._live.discard(stream)
                else:
                    continue
                self._changed = time.monotonic()

    def settled(self, age_s: float) -> bool:
        with self._lock:
            return bool(self._live) and time.monotonic() - self._changed >= age_s

    def stop(self) -> None:
        if self._events.poll() is None:
            self._events.terminate()
        self._events.wait(10.0)
        if self._events.stdout is not None:
            self._events.stdout.close()
        self.join(5.0)


class PipeFeeder(threading.Thread):
    """Writes the server's capture pipe in real time, as a microphone would be heard.

    Nothing until a client records (a record stream ``RecordStreams.settled`` for
    ``settle_s``): the pipe source waits for data rather than inventing any, so the client's
    first frame is the first frame of ``render`` (measured: bit-exact, lag 0, at 16 and
    48 kHz; frames written before the stream opens would reach it late, as a backlog). Then
    ``render()`` -> (frames, 2) int16 is called whenever the frames written are less than
    ``margin_s`` [s] ahead of the wall clock (``time.monotonic``) since the start; between
    calls the thread sleeps. The writer is the clock: when it falls behind, the client's
    callbacks wait (a capture watchdog sees a stall after its timeout). The pipe is opened
    read-write, so a write never meets a closed pipe.

    started : time.monotonic() of stream time 0 (None before a client records).
    late : writes that found the clock past what was written (the render fell behind).
    frames : frames of ``render`` written.
    """

    def __init__(self, server: PulseServer, render: Callable[[], npt.NDArray[np.int16]],
                 margin_s: float = 0.05, settle_s: float = 0.1) -> None:
        super().__init__(daemon=True, name="pulse-pipe-feeder")
        self.render, self.margin_s, self.settle_s = render, margin_s, settle_s
        self.rate = server.rate
        self._fd = os.open(server.mic_fifo, os.O_RDWR)
        self._streams = RecordStreams(server)
        self._done = threading.Event()
        self.error: BaseException | None = None
        self.started: float | None = None
        self.late = 0
        self.frames = 0

    def run(self) -> None:
        self._streams.start()
        try:
            self._feed()
        except BaseException as exc:  # reported by stop() in the test's thread
            self.error = exc

    def _feed(self) -> None:
        period = self.margin_s / 4
        while not self._done.is_set():
            now = time.monotonic()
            if self.started is None:
                if self._streams.settled(self.settle_s):
                    self.started = now
                    continue
            else:
                if 0 < self.frames < (now - self.started) * self.rate:
                    self.late += 1
                while self.frames < (time.monotonic() - self.started + self.margin_s) * self.rate:
                    frames = self.render()
                    os.write(self._fd, np.ascontiguousarray(frames, dtype="<i2").tobytes())
                    self.frames += frames.shape[0]
            self._done.wait(period)

    def stop(self) -> None:
        """Stop writing and following the streams; re-raise what failed in the thread."""
        self._done.set()
        self.join(10.0)
        self._streams.stop()
        os.close(self._fd)
        if self.error is not None:
            raise self.error

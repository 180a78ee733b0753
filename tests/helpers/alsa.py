"""Real ALSA capture devices without hardware: ALSA's ``file`` PCM plugin under a temporary HOME.

Each device reads its samples from an ``infile`` (a FIFO fed by a writer thread here), wrapped
in a ``plug`` PCM fixing S16_LE / 2 channels / the rate (NOTES.md). PortAudio probes devices at
start-up (opening and closing each FIFO once): the writer restarts from its first sample after
every BrokenPipeError, so the stream that stays open sees the data from the start.
"""

from __future__ import annotations

import ctypes.util
import os
import threading
import time
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

HAVE_PORTAUDIO = ctypes.util.find_library("portaudio") is not None
NO_PORTAUDIO_REASON = "libportaudio2 is not installed (apt-get install -y libportaudio2)"


def write_asoundrc(home: Path, devices: dict[str, Path], rate: int) -> None:
    """One capture PCM per name, fed from the given infile."""
    lines = []
    for name, infile in devices.items():
        lines.append(
            f'pcm.{name}_raw {{ type file slave {{ pcm "null" }} file "/dev/null" '
            f'infile "{infile}" format "raw" }}\n'
            f'pcm.{name} {{ type plug slave {{ pcm "{name}_raw" format S16_LE rate {rate} '
            f"channels 2 }} }}\n"
        )
    (home / ".asoundrc").write_text("".join(lines))


class FifoWriter(threading.Thread):
    """Feeds a FIFO with int16 stereo frames.

    chunk = None writes everything at once (the pipe paces it); otherwise ``chunk`` frames every
    ``period_s``. After ``stall_after`` frames it stops writing (device stalls, FIFO kept open)
    until ``resume`` is set, then continues in a loop. ``stalled`` is set when it stops;
    ``stalled_at`` is the time.monotonic() of its last write.
    """

    def __init__(
        self,
        fifo: Path,
        frames: npt.NDArray[np.int16],
        chunk: int | None = None,
        period_s: float = 0.1,
        stall_after: int | None = None,
    ) -> None:
        super().__init__(daemon=True, name=f"fifo-writer-{fifo.name}")
        if not fifo.exists():
            os.mkfifo(fifo)
        self.fifo, self.frames, self.chunk, self.period_s = fifo, frames, chunk, period_s
        self.stall_after = stall_after
        self.stop = threading.Event()
        self.resume = threading.Event()
        self.stalled = threading.Event()
        self.stalled_at = 0.0
        self._written = 0

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                with self.fifo.open("wb") as fh:
                    self._feed(fh)
            except BrokenPipeError:
                continue

    def _feed(self, fh) -> None:
        data = self.frames
        if self.chunk is None:
            fh.write(data.tobytes())
            fh.flush()
            self.stop.wait()
            return
        pos = 0
        while not self.stop.is_set():
            if (
                self.stall_after is not None
                and self._written >= self.stall_after
                and not self.resume.is_set()
            ):
                self.stalled.set()
                self.resume.wait()
            block = data[pos : pos + self.chunk]
            fh.write(block.tobytes())
            fh.flush()
            self._written += block.shape[0]
            self.stalled_at = time.monotonic()
            pos = (pos + self.chunk) % data.shape[0]
            self.stop.wait(self.period_s)

    def close(self) -> None:
        """Stop writing and unblock any reader (opening the FIFO if nobody holds it)."""
        self.stop.set()
        self.resume.set()
        try:
            fd = os.open(self.fifo, os.O_RDONLY | os.O_NONBLOCK)
            os.close(fd)
        except OSError:
            pass
        self.join(5)


class Devices:
    """Temporary HOME with FIFO-fed capture devices; PortAudio re-initialised on it."""

    def __init__(self, home: Path, monkeypatch: pytest.MonkeyPatch) -> None:
        self.home, self.monkeypatch, self.writers = home, monkeypatch, {}

    def start(self, **writers: FifoWriter) -> None:
        from service.sources.alsa import rescan_devices

        self.writers = writers
        write_asoundrc(self.home, {name: w.fifo for name, w in writers.items()}, 16000)
        for writer in writers.values():
            writer.start()
        self.monkeypatch.setenv("HOME", str(self.home))
        rescan_devices()

    def fifo(self, name: str) -> Path:
        return self.home / f"{name}.fifo"

    def stop(self) -> None:
        from service.sources.alsa import rescan_devices

        for writer in self.writers.values():
            writer.close()
        empty = self.home / "empty"
        empty.mkdir(exist_ok=True)
        self.monkeypatch.setenv("HOME", str(empty))
        rescan_devices()

"""Live capture from an ALSA device through PortAudio (python-sounddevice), with a watchdog.

``sounddevice`` is imported inside functions only: importing this module needs no PortAudio.
The PortAudio callback follows the real-time contract: it copies the two chosen channels into
a preallocated ring, counts ``input_overflow`` and returns (no logging, no allocation, no
lock). ``read()`` takes ``block_size`` frames out of the ring in the consumer's thread and
converts them to float32 +-1.

Dead device: when no frames arrive for ``stall_timeout_s`` while ``read()`` waits, or
PortAudio's ``finished_callback`` fires, ``read()`` raises ``DeviceLostError`` (the pipeline
holds the robot). Each later ``read()`` tries to reopen the device by name after a backoff
(doubling up to ``backoff_max_s``), re-initialising PortAudio first because it caches its
device list; it raises ``DeviceLostError`` again until the device is back. With
``reopen = false`` the read after the loss raises ``SourceError`` instead: the source has
failed for good (the runner ends with ``source_failed``).

Ring overrun: the ring keeps the newest frames; ``read()`` notices frames overwritten before
it took them, counts them in ``dropped_frames`` and skips them in ``first_sample``.
"""

from __future__ import annotations

import contextlib
import enum
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import numpy.typing as npt

from service.errors import SourceError
from service.messages import AudioBlock
from service.sources.base import SourceBase, SourceStats
from service.sources.config import AlsaSourceConfig, SampleFormat

_SCALE = {SampleFormat.INT16: 1 / 32768, SampleFormat.INT32: 1 / 2**31, SampleFormat.FLOAT32: 1.0}


class DeviceLostError(SourceError):
    """The capture device stopped delivering (or cannot be reopened yet); read() again later."""


class DeviceState(enum.Enum):
    RUNNING = "running"
    LOST = "lost"
    CLOSED = "closed"


def _sounddevice() -> Any:
    """Import sounddevice on first use; a missing PortAudio becomes a SourceError."""
    try:
        import sounddevice
    except ImportError as exc:
        raise SourceError(f"python-sounddevice is not installed ({exc})") from exc
    except OSError as exc:
        raise SourceError(
            f"PortAudio is not available ({exc}); install the Debian package libportaudio2"
        ) from exc
    return sounddevice


# PortAudio is not thread-safe: Pa_Terminate while a stream is closing in the helper thread,
# or closing a stream Pa_Terminate already freed, is a use-after-free (it segfaulted CI).
# ``_PORTAUDIO`` guards opening, rescanning and the count of streams still closing; rescan
# waits until none is. A close itself runs outside it, because a stuck device can block it
# for long, and opening another stream meanwhile is safe (Pa_CloseStream unlinks the stream
# first). Each stream remembers the PortAudio generation it was opened in.
_PORTAUDIO = threading.Condition()
_PORTAUDIO_WAIT_S = 10.0
_generation = 0
_closing = 0


@contextlib.contextmanager
def _portaudio(what: str) -> Iterator[None]:
    """Hold PortAudio for ``what``; SourceError if another thread keeps it for 10 s."""
    if not _PORTAUDIO.acquire(timeout=_PORTAUDIO_WAIT_S):
        raise SourceError(f"{what}: PortAudio is busy")
    try:
        yield
    finally:
        _PORTAUDIO.release()


def rescan_devices() -> None:
    """Re-initialise PortAudio so it re-reads the ALSA configuration and device list.

    Kills every open PortAudio stream of the process (PortAudio has no hot-plug; the
    sounddevice maintainers advise this private pair, issues #125 and #382). Waits for the
    streams still closing in helper threads; SourceError if one is stuck for 10 s.
    """
    global _generation
    sd = _sounddevice()
    with _portaudio("cannot rescan capture devices"):
        if not _PORTAUDIO.wait_for(lambda: _closing == 0, timeout=_PORTAUDIO_WAIT_S):
            raise SourceError("cannot rescan capture devices: a capture stream is stuck closing")
        _generation += 1
        sd._terminate()
        sd._initialize()


def _start_closing(stream: Any, generation: int) -> threading.Thread | None:
    """Close ``stream`` in a daemon thread; None if PortAudio already freed it (rescanned)."""
    global _closing
    with _PORTAUDIO:
        if generation != _generation:
            return None
        _closing += 1
    closer = threading.Thread(target=_close, args=(stream,), name="alsa-close", daemon=True)
    closer.start()
    return closer


def _close(stream: Any) -> None:
    global _closing
    try:
        stream.close(ignore_errors=True)
    finally:
        with _PORTAUDIO:
            _closing -= 1
            _PORTAUDIO.notify_all()


def list_input_devices() -> list[dict[str, Any]]:
    """Capture devices PortAudio sees: index, name, host API, input channels, default rate."""
    sd = _sounddevice()
    hostapis = sd.query_hostapis()
    return [
        {
            "index": int(dev["index"]),
            "name": str(dev["name"]),
            "hostapi": str(hostapis[dev["hostapi"]]["name"]),
            "max_input_channels": int(dev["max_input_channels"]),
            "default_samplerate": float(dev["default_samplerate"]),
        }
        for dev in sd.query_devices()
        if dev["max_input_channels"] > 0
    ]


def resolve_input_device(device: str | int | None) -> str:
    """PortAudio name of the input device ``device`` designates (a case-insensitive name
    substring, an index, or None for the default), as AlsaSource opens it; SourceError naming
    the input devices there are if there is none or several."""
    sd = _sounddevice()
    try:
        with _portaudio(f"capture device {device!r}"):
            info = sd.query_devices(device, "input")
    except (ValueError, sd.PortAudioError) as exc:
        names = ", ".join(repr(d["name"]) for d in list_input_devices()) or "none"
        which = "default capture device" if device is None else f"capture device {device!r}"
        raise SourceError(f"{which}: {exc} (input devices: {names})") from exc
    return str(info["name"])


class CaptureRing:
    """Single-producer single-consumer ring of (frames, 2) samples that keeps the newest.

    ``written`` counts every frame ever written: frame k of the stream sits at row k % capacity
    until it is overwritten, at which point ``take`` reports it lost.
    """

    def __init__(self, capacity: int, dtype: npt.DTypeLike) -> None:
        self.capacity = capacity
        self._buf = np.zeros((capacity, 2), dtype=dtype)
        self.written = 0

    def write(self, indata: npt.NDArray, ch0: int, ch1: int) -> None:
        """Copy columns ch0, ch1 of ``indata`` (frames, channels) in. Real-time safe."""
        n = indata.shape[0]
        start = self.written % self.capacity
        first = min(n, self.capacity - start)
        self._buf[start : start + first, 0] = indata[:first, ch0]
        self._buf[start : start + first, 1] = indata[:first, ch1]
        if first < n:
            self._buf[: n - first, 0] = indata[first:, ch0]
            self._buf[: n - first, 1] = indata[first:, ch1]
        self.written += n

    def take(self, start: int, n: int) -> tuple[npt.NDArray | None, int]:
        """Copy of frames [start, start + n), or (None, oldest frame still held) if overwritten."""
        oldest = self.written - self.capacity
        if start < oldest:
            return None, oldest
        idx = np.arange(start, start + n) % self.capacity
        out = self._buf[idx]
        oldest = self.written - self.capacity  # the writer may have lapped us while we copied
        return (out, start) if start >= oldest else (None, oldest)


class AlsaSource(SourceBase):
    """Frame source on a live capture device; see the module docstring.

    device_name : the PortAudio name it was resolved to (reopens use it).
    state : DeviceState. last_progress : time.monotonic() when read() last saw new frames.
    lost_at : time.monotonic() when the device was last declared lost.
    stream_latency_s : input latency PortAudio reports for the open stream [s].
    """

    def __init__(self, config: AlsaSourceConfig) -> None:
        super().__init__(config.sample_rate, config.block_size)
        self.config = config
        self.state = DeviceState.CLOSED
        self._overflows = self._dropped = self._losses = self._reopens = 0
        self._backoff = config.backoff_initial_s
        self._lost_because = ""
        self._next_attempt = 0.0
        self._closer: threading.Thread | None = None
        self._wake = threading.Event()
        self.device_name = resolve_input_device(config.device)
        self._open()

    # ----------------------------------------------------------------- opening and closing
    def _open(self) -> None:
        sd = _sounddevice()
        cfg = self.config
        self._ring = CaptureRing(round(cfg.ring_seconds * cfg.sample_rate), cfg.dtype.value)
        self._read_pos = 0
        self._finished = threading.Event()
        ring, (ch0, ch1) = self._ring, cfg.channels

        def callback(indata: npt.NDArray, frames: int, time_info: Any, status: Any) -> None:
            if status.input_overflow:
                self._overflows += 1
            ring.write(indata, ch0, ch1)
            self._wake.set()

        what = f"capture device {self.device_name!r}"
        try:
            self._start_stream(sd, callback, what)
        except (ValueError, sd.PortAudioError) as exc:
            raise SourceError(f"{what}: cannot open: {exc}") from exc
        self.state = DeviceState.RUNNING
        self._opened_at = self.last_progress = time.monotonic()
        self._seen_written = 0
        self.stream_latency_s = float(self._stream.latency)

    def _start_stream(self, sd: Any, callback: Any, what: str) -> None:
        """Open and start the PortAudio stream (holding PortAudio; see _PORTAUDIO_LOCK)."""
        cfg, n_channels = self.config, max(self.config.channels) + 1
        with _portaudio(what):
            sd.check_input_settings(
                device=self.device_name,
                channels=n_channels,
                dtype=cfg.dtype.value,
                samplerate=cfg.sample_rate,
            )
            self._stream = sd.InputStream(
                device=self.device_name,
                channels=n_channels,
                samplerate=cfg.sample_rate,
                dtype=cfg.dtype.value,
                blocksize=cfg.block_size,
                latency=cfg.latency,
                callback=callback,
                finished_callback=self._finished.set,
            )
            self._stream.start()
            self._generation = _generation

    def _teardown(self) -> None:
        """Close the stream in a helper thread: a stuck device may block close() for long."""
        stream, self._stream = self._stream, None
        if stream is not None:
            self._closer = _start_closing(stream, self._generation)

    def close(self) -> None:
        """Close the stream, waiting at most ``close_timeout_s`` for a stuck device."""
        if self.state is not DeviceState.CLOSED:
            self._teardown()
            self.state = DeviceState.CLOSED
        if self._closer is not None:
            self._closer.join(self.config.close_timeout_s)

    @property
    def stats(self) -> SourceStats:
        return SourceStats(
            blocks=self._blocks,
            frames=self._blocks * self.block_size,
            overflows=self._overflows,
            dropped_frames=self._dropped,
            device_losses=self._losses,
            reopens=self._reopens,
        )

    # ------------------------------------------------------------------------ reading
    def read(self) -> AudioBlock:
        """Next block; raises DeviceLostError while the device is away (never returns None)."""
        if self.state is DeviceState.CLOSED:
            raise SourceError(f"capture device {self.device_name!r}: source is closed")
        if self.state is DeviceState.LOST:
            if not self.config.reopen:  # the run ends: the service reports a source failure
                raise SourceError(f"capture device {self.device_name!r} lost "
                                  f"({self._lost_because}); source.reopen is false")
            self._reopen()
        self._wait_for_block()
        return self._take_block()

    def _wait_for_block(self) -> None:
        """Block until the ring holds a block, or declare the device lost (watchdog)."""
        ring, need, timeout = (
            self._ring,
            self._read_pos + self.block_size,
            self.config.stall_timeout_s,
        )
        while True:
            self._wake.clear()
            now = time.monotonic()
            if ring.written != self._seen_written:
                self._seen_written, self.last_progress = ring.written, now
            if ring.written >= need:
                return
            if self._finished.is_set():
                self._lose("the stream finished (device gone)")
            if now - self.last_progress >= timeout:
                self._lose(f"no audio for {timeout:.3g} s")
            self._wake.wait(self.last_progress + timeout - now)

    def _take_block(self) -> AudioBlock:
        while True:
            raw, start = self._ring.take(self._read_pos, self.block_size)
            if raw is not None:
                break
            self._dropped += start - self._read_pos
            self._skip(start - self._read_pos)
            self._read_pos = start
        self._read_pos += self.block_size
        scale = _SCALE[self.config.dtype]
        return self._stamp(raw.astype(np.float32) * np.float32(scale))

    # ------------------------------------------------------------------ loss and reopen
    def _lose(self, why: str) -> None:
        self._losses += 1
        self.lost_at = time.monotonic()
        self._teardown()
        self.state = DeviceState.LOST
        self._backoff = self.config.backoff_initial_s
        self._next_attempt = self.lost_at + self._backoff
        self._lost_because = why
        raise DeviceLostError(f"capture device {self.device_name!r}: {why}")

    def _reopen(self) -> None:
        """One reopen attempt after the backoff delay; DeviceLostError if it fails."""
        delay = self._next_attempt - time.monotonic()
        if delay > 0:
            threading.Event().wait(delay)
        retry_in = self._backoff
        self._next_attempt = time.monotonic() + retry_in
        self._backoff = min(2 * self._backoff, self.config.backoff_max_s)
        # each message keeps the cause of the loss: the status shows only the latest one
        lost = f"lost ({self._lost_because})"
        if self._closer is not None and self._closer.is_alive():
            raise DeviceLostError(
                f"capture device {self.device_name!r} {lost}: still closing, "
                f"will retry in {retry_in:.3g} s"
            )
        try:
            rescan_devices()  # PortAudio caches its device list
            self._open()
        except SourceError as exc:
            raise DeviceLostError(f"{exc}; {lost}, will retry in {retry_in:.3g} s") from exc
        gap = round((self._opened_at - self.lost_at) * self.sample_rate)
        self._dropped += gap
        self._skip(gap)
        self._reopens += 1

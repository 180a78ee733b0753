"""A speaker node's players: one source's beacon looped without end (beacon mode), or its
noise following the service's identification schedule (unknown-signal mode).

The beacon samples are those of ``aural-servo beacons`` (``service.beacons.files.beacon_period``),
one code period looped, so the sound is the file's whatever the start. The noise
(``noise_loop``) is the source's signal as the simulated room makes it
(``service.sources.signals.make_signal``: white noise at -20 dBFS RMS unless the simulated
room's ``[[source.sources]]`` say otherwise), ``NOISE_LOOP_S`` of it looped. The PortAudio
callback follows the real-time contract: it copies from the preallocated loop into the
device's buffer (``OUTPUT_LATENCY_S`` long), counts underflows and returns (no logging, no
allocation, no lock).
``sounddevice`` is imported inside functions only: importing this module needs no PortAudio.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from service.errors import SourceError

if TYPE_CHECKING:
    from service.config import ServiceConfig
    from service.pipeline.schedule import IdentificationSchedule

# The output buffer [s]. Nothing waits on a beacon, so it can be long: PortAudio's "high"
# latency is 35 ms on a PulseAudio sink, which a loaded host can miss (an underrun is a
# click and shifts the code's phase).
OUTPUT_LATENCY_S = 0.25
NOISE_LOOP_S = 8.0  # length of a source's looped noise [s]: far longer than any GCC frame


def _sounddevice() -> Any:
    """Import sounddevice on first use; a missing PortAudio becomes a SourceError."""
    try:
        import sounddevice
    except (ImportError, OSError) as exc:
        raise SourceError(f"cannot play sound: python-sounddevice or PortAudio (Debian package "
                          f"libportaudio2) is missing ({exc})") from exc
    return sounddevice


def output_device_names() -> list[str]:
    """Names of the playback devices PortAudio sees."""
    sd = _sounddevice()
    return [str(d["name"]) for d in sd.query_devices() if d["max_output_channels"] > 0]


def resolve_output_device(device: str | int | None) -> str:
    """PortAudio name of the playback device ``device`` designates (a case-insensitive name
    substring, an index, or None for the default); SourceError naming the playback devices
    there are if there is none or several."""
    sd = _sounddevice()
    try:
        info = sd.query_devices(device, "output")
    except (ValueError, sd.PortAudioError) as exc:
        names = ", ".join(map(repr, output_device_names())) or "none"
        which = "default playback device" if device is None else f"playback device {device!r}"
        raise SourceError(f"{which}: {exc} (playback devices: {names})") from None
    return str(info["name"])


def copy_loop(out: npt.NDArray[np.int16], loop: npt.NDArray[np.int16], position: int) -> int:
    """Copy ``loop`` (n,) from ``position`` on into ``out``, wrapping round; the position
    after the last sample copied."""
    n, done = loop.size, 0
    position %= n
    while done < out.size:
        take = min(out.size - done, n - position)
        out[done:done + take] = loop[position:position + take]
        done += take
        position = (position + take) % n
    return position


def noise_loop(config: ServiceConfig, index: int) -> npt.NDArray[np.int16]:
    """(NOISE_LOOP_S * rate,) int16: source ``index``'s (1-based) noise, deterministic: the
    simulated room's signal of that source (its seed included) when the configuration has
    one, else white noise at -20 dBFS RMS seeded as the room's default source ``index``."""
    from service.sources import SimSourceConfig
    from service.sources.signals import WhiteNoise, make_signal

    source, rate = config.source, config.source.sample_rate
    if isinstance(source, SimSourceConfig):
        signal, seed = source.sources[index - 1].signal, source.seed
    else:
        signal, seed = WhiteNoise(seed_offset=index - 1), 0
    noise = make_signal(signal, rate, seed, index - 1).generate(round(NOISE_LOOP_S * rate))
    return np.clip(np.round(noise * 32767.0), -32768, 32767).astype(np.int16)


class LoopPlayer:
    """Loops ``period`` on a mono output stream until closed (a context manager).

    period : (n,) int16 samples, played from the first one, then again and again.
    device : PortAudio name (``resolve_output_device``). sample_rate : [Hz].
    on_finished : called from PortAudio's thread when the stream ends by itself (the device
    went away) or is closed.
    underflows : callbacks PortAudio flagged with an output underflow (a gap was heard).
    latency_s : output latency PortAudio reports for the open stream [s].
    """

    def __init__(self, period: npt.NDArray[np.int16], device: str, sample_rate: int,
                 on_finished: Callable[[], None]) -> None:
        sd = _sounddevice()
        self._period = np.ascontiguousarray(period, dtype=np.int16)
        self._position = 0
        self.underflows = 0
        try:
            sd.check_output_settings(device=device, channels=1, dtype="int16",
                                     samplerate=sample_rate)
            self._stream = sd.OutputStream(
                device=device, channels=1, samplerate=sample_rate, dtype="int16",
                latency=OUTPUT_LATENCY_S, callback=self._callback, finished_callback=on_finished,
            )
            self._stream.start()
        except (ValueError, sd.PortAudioError) as exc:
            raise SourceError(f"playback device {device!r}: cannot open: {exc}") from None
        self.latency_s = float(self._stream.latency)

    def _callback(self, outdata: npt.NDArray[np.int16], frames: int, time_info: Any,
                  status: Any) -> None:
        if status.output_underflow:
            self.underflows += 1
        self._fill(outdata[:, 0], time_info)

    def _fill(self, out: npt.NDArray[np.int16], time_info: Any) -> None:
        """Fill ``out`` (frames,) with the next samples of the loop."""
        self._position = copy_loop(out, self._period, self._position)

    @property
    def active(self) -> bool:
        """True while the stream plays."""
        return bool(self._stream.active)

    def close(self) -> None:
        """Stop the stream at once and close it."""
        self._stream.abort(ignore_errors=True)
        self._stream.close(ignore_errors=True)

    def __enter__(self) -> LoopPlayer:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class SchedulePlayer(LoopPlayer):
    """Plays source ``index``'s ``loop`` when the schedule it follows says so, silence
    otherwise (no schedule: silence).

    ``follow(schedule)`` (from any thread) takes a new schedule or None. At the first callback
    of a schedule, the stream frame that will sound at its start is found from PortAudio's
    time of the buffer's DAC output (its output latency compensated) and the wall clock;
    frame f then plays schedule sample s = f - anchor, ``loop[s mod n]`` inside the source's
    on-intervals (``IdentificationSchedule.on_intervals``), so the sound depends only on the
    schedule, not on the callbacks' sizes.
    """

    def __init__(self, loop: npt.NDArray[np.int16], index: int, device: str, sample_rate: int,
                 on_finished: Callable[[], None]) -> None:
        self.index, self.sample_rate = index, sample_rate
        # (schedule, its on-intervals) as one reference: the callback reads it once
        self._plan: tuple[IdentificationSchedule,
                          tuple[tuple[int, int | None], ...]] | None = None
        self._anchored: IdentificationSchedule | None = None
        self._anchor = 0  # stream frame that sounds at the anchored schedule's start
        self._frames = 0  # stream frames filled so far
        super().__init__(loop, device, sample_rate, on_finished)

    def follow(self, schedule: IdentificationSchedule | None) -> None:
        """Play ``schedule`` from now on (None: silence)."""
        self._plan = (None if schedule is None
                      else (schedule, schedule.on_intervals(self.index, self.sample_rate)))

    def _fill(self, out: npt.NDArray[np.int16], time_info: Any) -> None:
        """Fill ``out`` (frames,) with the schedule's samples of the frames it holds."""
        first, frames, plan = self._frames, out.size, self._plan
        self._frames += frames
        out[:] = 0
        if plan is None:
            return
        schedule, intervals = plan
        if schedule is not self._anchored:
            ahead = time_info.outputBufferDacTime - time_info.currentTime  # [s]
            if not 0.0 < ahead < 10.0:  # a host API that does not report it
                ahead = self.latency_s
            sounds_ns = time.time_ns() + round(ahead * 1e9)  # when ``first`` will be heard
            self._anchor = first + round((schedule.start_ns - sounds_ns) * self.sample_rate
                                         / 1e9)
            self._anchored = schedule
        s0 = first - self._anchor  # schedule sample of out[0]
        for a, b in intervals:
            lo, hi = max(a, s0), s0 + frames if b is None else min(b, s0 + frames)
            if lo < hi:
                copy_loop(out[lo - s0:hi - s0], self._period, lo)

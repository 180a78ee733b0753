"""A speaker node's player: one source's beacon, looped without end on a playback device.

The samples are those of ``aural-servo beacons`` (``service.beacons.files.beacon_period``),
one code period looped, so the sound is the file's whatever the start. The PortAudio
callback follows the real-time contract: it copies from the preallocated period into the
device's buffer (``OUTPUT_LATENCY_S`` long), counts underflows and returns (no logging, no
allocation, no lock).
``sounddevice`` is imported inside functions only: importing this module needs no PortAudio.
"""

from __future__ import annotations

from collections.abc import Callable
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt

from service.errors import SourceError

# The output buffer [s]. Nothing waits on a beacon, so it can be long: PortAudio's "high"
# latency is 35 ms on a PulseAudio sink, which a loaded host can miss (an underrun is a
# click and shifts the code's phase).
OUTPUT_LATENCY_S = 0.25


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
        """Fill ``outdata`` (frames, 1) with the next ``frames`` samples of the loop."""
        if status.output_underflow:
            self.underflows += 1
        period, n = self._period, self._period.size
        position, done = self._position, 0
        while done < frames:
            take = min(frames - done, n - position)
            outdata[done:done + take, 0] = period[position:position + take]
            done += take
            position = (position + take) % n
        self._position = position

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


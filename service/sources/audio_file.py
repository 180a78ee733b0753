"""Audio files, opened and read with the problem named: missing, empty, truncated, corrupt,
unsupported, an absurd rate or too few channels raise ``SourceError`` naming the file.

Anything libsndfile reads works (WAV PCM 16/24/32, float, double, FLAC, ...). Used by the file
source (``wav.WavSource``) and by the simulated room's file signals (``signals.FileSignal``).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt
import soundfile as sf
import soxr

from service.errors import SourceError

_UNKNOWN_SIZES = (0, 0xFFFFFFFF)  # streaming writers leave these in the RIFF header
# A recording of two microphones below 1 kHz or above 384 kHz is a corrupt header, not audio.
MIN_FILE_RATE = 1000
MAX_FILE_RATE = 384000


def _riff_truncation(path: Path) -> str | None:
    """For a RIFF WAV, the problem if its data chunk is shorter than the header declares."""
    size = path.stat().st_size
    with path.open("rb") as fh:
        if fh.read(4) != b"RIFF":
            return None
        fh.seek(12)
        while True:
            head = fh.read(8)
            if len(head) < 8:
                return None
            chunk_id, chunk_size = head[:4], struct.unpack("<I", head[4:])[0]
            if chunk_id == b"data":
                have = size - fh.tell()
                if chunk_size not in _UNKNOWN_SIZES and chunk_size > have:
                    return f"truncated: header declares {chunk_size} data bytes, file holds {have}"
                return None
            fh.seek(chunk_size + (chunk_size & 1), 1)


def open_checked(path: Path) -> sf.SoundFile:
    """Open ``path`` for reading or raise SourceError saying what is wrong with it."""
    if not path.exists():
        raise SourceError(f"{path}: no such file")
    if path.is_dir():
        raise SourceError(f"{path}: is a directory, not an audio file")
    if path.stat().st_size == 0:
        raise SourceError(f"{path}: empty file (0 bytes)")
    problem = _riff_truncation(path)
    if problem:
        raise SourceError(f"{path}: {problem}")
    try:
        handle = sf.SoundFile(str(path))
    except (sf.LibsndfileError, RuntimeError) as exc:
        detail = str(exc).split(": ", 1)[-1] if ": " in str(exc) else str(exc)
        raise SourceError(f"{path}: unsupported or corrupt audio file ({detail})") from exc
    if handle.frames == 0:
        handle.close()
        raise SourceError(f"{path}: no audio frames ({handle.format}/{handle.subtype})")
    if not MIN_FILE_RATE <= handle.samplerate <= MAX_FILE_RATE:
        handle.close()
        raise SourceError(
            f"{path}: sample rate {handle.samplerate} Hz is outside "
            f"{MIN_FILE_RATE}..{MAX_FILE_RATE} Hz (corrupt header?)"
        )
    return handle


def check_channels(path: Path, available: int, wanted: Sequence[int]) -> None:
    if max(wanted) >= available:
        raise SourceError(
            f"{path}: has {available} channel(s), channel index {max(wanted)} was asked for"
        )


def read_channels(path: Path, channels: Sequence[int], sample_rate: int) -> npt.NDArray:
    """Whole file, chosen channels, at ``sample_rate``: (n, len(channels)) float32."""
    with open_checked(Path(path)) as fh:
        check_channels(Path(path), fh.channels, channels)
        data = read_frames(fh, Path(path), fh.frames)[:, list(channels)]
        if fh.samplerate != sample_rate:
            data = soxr.resample(data, fh.samplerate, sample_rate, quality="HQ")
    return np.ascontiguousarray(data, dtype=np.float32)


def read_frames(fh: sf.SoundFile, path: Path, frames: int,
          out: npt.NDArray[np.float32] | None = None) -> npt.NDArray[np.float32]:
    """Up to ``frames`` frames (n, channels) float32, into ``out`` (frames, channels) when
    given (then the frames read are its first rows, and the result a view of them)."""
    try:
        return fh.read(frames, dtype="float32", always_2d=True, out=out)
    except (sf.LibsndfileError, RuntimeError) as exc:
        raise SourceError(f"{path}: corrupt or truncated audio data ({exc})") from exc

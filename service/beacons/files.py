"""The beacon files a user plays on real loudspeakers: ``source_1.wav`` ... ``source_N.wav``.

Each is mono 16-bit PCM at the source's sample rate and holds a whole number of code periods
(identical, sample for sample), so that any player looping it plays source k's beacon with no
seam. The codes are those of ``[beacons]`` (``service.beacons.codes.scaled_code``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import numpy.typing as npt

from service.beacons.codes import scaled_code
from service.config import ServiceConfig
from service.errors import SourceError

PCM_FULL_SCALE = 32767


def beacon_period(config: ServiceConfig, index: int) -> npt.NDArray[np.int16]:
    """(period,) int16 samples of one code period of source ``index`` (0-based) at
    ``level_dbfs``: what every file and every speaker node loops."""
    beacons, rate = config.beacons, config.source.sample_rate
    return np.round(scaled_code(index, beacons, rate) * PCM_FULL_SCALE).astype(np.int16)


def beacon_pcm(config: ServiceConfig, index: int, seconds: float) -> npt.NDArray[np.int16]:
    """(periods x period,) int16 samples of source ``index`` (0-based): its code at
    ``level_dbfs``, repeated over the fewest whole periods lasting ``seconds`` [s] or more."""
    periods = max(1, math.ceil(seconds * config.source.sample_rate
                               / config.beacons.period_samples))
    return np.tile(beacon_period(config, index), periods)


def write_beacon_files(config: ServiceConfig, out: Path, seconds: float) -> list[Path]:
    """Write ``out/source_{k}.wav`` for k = 1 .. n_sources (``beacon_pcm``); the paths."""
    import soundfile  # libsndfile: only for the commands that write audio

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(config.source_count()):
        path = out / f"source_{k + 1}.wav"
        try:
            soundfile.write(path, beacon_pcm(config, k, seconds), config.source.sample_rate,
                            subtype="PCM_16")
        except (OSError, RuntimeError) as exc:  # libsndfile reports as RuntimeError
            raise SourceError(f"{path}: cannot write ({exc})") from None
        paths.append(path)
    return paths

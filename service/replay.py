"""Replay a recording through the pipeline as fast as possible (no bus): one record per hop."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from pydantic import ValidationError

from service.config import IdentificationConfig, ServiceConfig, gcc_at_source_rate
from service.errors import ConfigError
from service.home import HomeFile
from service.pipeline.build import open_pipeline
from service.pipeline.pipeline import HopResult, ServicePipeline
from service.sources import FrameSource, WavSourceConfig

# Frames per block read: the pipeline cuts blocks at its hop ends, so the hops are the same for
# any size (tests/pipeline/test_block_invariance.py); larger blocks only read the file less often.
REPLAY_BLOCK = 8192


@dataclass
class ReplaySummary:
    """What a replay took: ``setup_s`` [s] to build the pipeline (compiled functions loaded from
    numba's cache, FFT planned) and open the file, then ``wall_s`` [s] to process ``audio_s``
    [s] of audio in ``hops`` hops."""

    hops: int = 0
    audio_s: float = 0.0
    wall_s: float = 0.0
    setup_s: float = 0.0

    @property
    def speed(self) -> float:
        """Audio seconds per wall second of processing (the set-up excluded: it does not grow
        with the recording)."""
        return self.audio_s / self.wall_s if self.wall_s > 0 else 0.0


def replay_config(
    base: ServiceConfig, path: Path, home: HomeFile, identify_seconds: float | None
) -> ServiceConfig:
    """The configuration of a replay: the file as source, at the home's sample rate (the file
    is resampled to it), with the GCC window, hop and band that ``base`` did not set scaled to
    that rate (``config.gcc_at_source_rate``)."""
    source = WavSourceConfig(path=path, sample_rate=home.sample_rate, block_size=REPLAY_BLOCK)
    update: dict[str, Any] = {"source": source, "n_sources": home.n_sources}
    if identify_seconds is not None:
        kept = base.identification.model_dump()  # the gap and the rest of the section stay
        try:
            update["identification"] = IdentificationConfig(
                **{**kept, "seconds_per_source": identify_seconds}
            )
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(part) for part in first["loc"]) or "identification"
            raise ConfigError(
                f"--identify-seconds {identify_seconds}: {first['msg']} ({where}; "
                f"identification.gap_s is {kept['gap_s']} s)"
            ) from None
    return gcc_at_source_rate(base.model_copy(update=update))


def hop_record(hop: HopResult) -> dict[str, Any]:
    """JSON-ready record: t [s], tau_s [s] (null when lost), confidence, state, twist ..."""
    sources = hop.tracks.sources
    return {
        "t": round(hop.tracks.time_s, 6),
        "tau_s": [None if s.state.value == "lost" else s.tau_s for s in sources],
        "confidence": [s.confidence for s in sources],
        "state": [s.state.value for s in sources],
        "servo_state": hop.servo.decision.state.value,
        "reason": hop.servo.decision.reason.value,
        "twist": hop.twist.as_array().tolist(),
    }


def replay(config: ServiceConfig, home: HomeFile) -> Iterator[HopResult]:
    """Every hop of the recording, in order."""
    with open_pipeline(config, home) as (source, pipeline):
        yield from _hops(pipeline, source)


def _hops(pipeline: ServicePipeline, source: FrameSource) -> Iterator[HopResult]:
    while (block := source.read()) is not None:
        yield from pipeline.push(block)


def replay_to(config: ServiceConfig, home: HomeFile, out: TextIO | None) -> ReplaySummary:
    """Replay, writing one JSON line per hop to ``out`` (None: none); the set-up is timed apart
    from the processing."""
    summary = ReplaySummary()
    started = time.perf_counter()
    with open_pipeline(config, home) as (source, pipeline):
        summary.setup_s = time.perf_counter() - started
        started = time.perf_counter()
        for hop in _hops(pipeline, source):
            summary.hops += 1
            summary.audio_s = hop.tracks.time_s
            if out is not None:
                out.write(json.dumps(hop_record(hop)) + "\n")
        summary.wall_s = time.perf_counter() - started
    return summary

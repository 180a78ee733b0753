"""``aural-servo tdoa FILE.wav``: run the TDOA tracker over a stereo recording, one line per hop.

The recording follows the identification protocol: source 1 alone for S seconds, then source 2
alone, ..., then all together; with ``--gap-seconds G`` each source's S seconds start with G
of silence (its onset's TDOA then picks its direct path among the reflections).
Channel 0 is microphone 1. Each hop prints ``t`` [s], ``tau_s``
(one per source in identification order, null when lost), ``std_s``, ``confidence``, ``state``
and ``phase`` (``identify:S<k>``, k from 1, or ``track``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf
from pydantic import ValidationError

from service.config import ServiceConfig, gcc_at_rate, read_toml
from service.errors import ConfigError, SourceError
from service.messages import AudioBlock, TdoaTracks, TrackState
from service.tracking import TdoaConfig, TdoaTracker
from service.tracking.onset import onset_detector

BLOCK = 1024  # frames per pushed block, as a live source would deliver them


@dataclass(frozen=True)
class TdoaRun:
    """What ``main`` needs: the file, the geometry, the protocol and the stage config."""

    path: Path
    n_sources: int
    spacing: float
    identify_seconds: float
    config: TdoaConfig
    as_json: bool
    gap_seconds: float = 0.0


def load_config(path: Path | None) -> TdoaConfig:
    """TdoaConfig from a TOML file (None: defaults): the [tdoa] section of a service
    configuration (its other sections are not used: the geometry comes from the options, the
    rate from the recording), or a file of [gcc] and [tracker] tables."""
    if path is None:
        return TdoaConfig()
    data = read_toml(path)
    service_file = bool(set(data) & set(ServiceConfig.model_fields))
    section = "tdoa" if service_file else ""
    try:
        return TdoaConfig.model_validate(data.get("tdoa", {}) if service_file else data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(part) for part in (section, *first["loc"]) if part)
        raise ConfigError(f"{path}: {where}: {first['msg']}") from None


def read_stereo(path: Path) -> tuple[np.ndarray, int]:
    """(n, 2) float32 samples and the sample rate [Hz]; SourceError/ConfigError on bad files."""
    if not path.is_file():
        raise SourceError(f"{path}: no such file" if not path.exists() else f"{path}: not a file")
    try:
        data, rate = sf.read(str(path), dtype="float32", always_2d=True)
    except (OSError, RuntimeError, sf.LibsndfileError) as exc:
        raise SourceError(f"cannot read {path}: {exc}") from exc
    if data.shape[1] != 2:
        raise ConfigError(f"{path} has {data.shape[1]} channels; a stereo file is needed")
    return np.ascontiguousarray(data), int(rate)


def format_hop(tracks: TdoaTracks, phase: str, as_json: bool) -> str:
    lost = [s.state is TrackState.LOST for s in tracks.sources]
    if as_json:
        return json.dumps({
            "t": round(tracks.time_s, 6),
            "sample": tracks.sample_index,
            "phase": phase,
            "tau_s": [None if gone else s.tau_s for s, gone in zip(tracks.sources, lost,
                                                                  strict=True)],
            "std_s": [s.std_s for s in tracks.sources],
            "confidence": [round(s.confidence, 4) for s in tracks.sources],
            "state": [s.state.value for s in tracks.sources],
        })
    cells = [
        f"{'lost':>18}" if gone
        else f"{s.tau_s * 1e6:8.1f}us {s.confidence:4.2f} {s.state.value[0]}"
        for s, gone in zip(tracks.sources, lost, strict=True)
    ]
    return f"{tracks.time_s:9.3f}  {phase:<10} " + "  ".join(cells)


def main(run: TdoaRun) -> int:
    """Identify each source in turn (if asked), then track; print every hop."""
    samples, rate = read_stereo(run.path)
    config = run.config.model_copy(update={"gcc": gcc_at_rate(run.config.gcc, rate)})
    tracker = TdoaTracker(config, run.n_sources, run.spacing, rate)
    n_id = round(run.identify_seconds * rate)
    if n_id * run.n_sources >= samples.shape[0]:
        raise ConfigError(
            f"{run.path} lasts {samples.shape[0] / rate:.2f} s: too short for "
            f"{run.n_sources} x {run.identify_seconds} s of identification plus tracking"
        )
    out = sys.stdout
    pos = 0
    for i in range(run.n_sources if n_id > 0 else 0):
        tracker.begin_identification(i)
        onset = _onset_tau(tracker, samples[pos : pos + n_id], pos, rate, run.gap_seconds)
        phase = f"identify:S{i + 1}"  # sources are numbered from 1, as everywhere
        pos = _stream(tracker, samples, pos, pos + n_id, rate, phase, run.as_json, out)
        tracker.end_identification(onset)
    _stream(tracker, samples, pos, samples.shape[0], rate, "track", run.as_json, out)
    return 0


def _onset_tau(tracker: TdoaTracker, slot: np.ndarray, first: int, rate: int,
               gap_seconds: float) -> float | None:
    """The TDOA [s] of the source's onset in a slot that starts with ``gap_seconds`` of
    silence (None without a gap, or when no onset is found)."""
    if gap_seconds <= 0:
        return None
    onset = onset_detector(tracker, rate, gap_seconds)
    onset.feed(slot, first)
    return onset.tau_s()


def _stream(tracker: TdoaTracker, samples: np.ndarray, start: int, stop: int, rate: int,
            phase: str, as_json: bool, out) -> int:
    for pos in range(start, stop, BLOCK):
        block = AudioBlock(samples[pos : min(pos + BLOCK, stop)], pos, rate, 0.0)
        for tracks in tracker.push(block):
            print(format_hop(tracks, phase, as_json), file=out)
    return stop


def _handler(args: argparse.Namespace) -> int:
    if args.sources < 1:
        raise ConfigError("--sources must be >= 1")
    if not (math.isfinite(args.spacing) and args.spacing > 0):
        raise ConfigError("--spacing must be a positive distance [m]")
    if not (math.isfinite(args.identify_seconds) and args.identify_seconds >= 0):
        raise ConfigError(f"--identify-seconds must be >= 0 [s], got {args.identify_seconds}")
    if not math.isfinite(args.gap_seconds):
        raise ConfigError(f"--gap-seconds must be a duration [s], got {args.gap_seconds}")
    if args.gap_seconds != 0 and not 0 < args.gap_seconds < args.identify_seconds / 2:
        raise ConfigError("--gap-seconds must be >= 0 and under half of --identify-seconds")
    run = TdoaRun(Path(args.file), args.sources, args.spacing, args.identify_seconds,
                  load_config(Path(args.config) if args.config else None), args.json,
                  args.gap_seconds)
    return main(run)


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "tdoa", help="track per-source TDOAs in a stereo WAV (identification protocol)"
    )
    parser.add_argument("file", metavar="FILE.wav", help="stereo recording; channel 0 = mic 1")
    parser.add_argument("--sources", type=int, required=True, help="number of sources N")
    parser.add_argument("--spacing", type=float, required=True, help="microphone spacing D [m]")
    parser.add_argument("--identify-seconds", type=float, default=0.0,
                        help="each source plays alone this long first, in order [s] (0: none)")
    parser.add_argument("--gap-seconds", type=float, default=0.0,
                        help="each identification slot starts with this much silence: the "
                        "source's onset then picks its direct path [s] (0: none)")
    parser.add_argument("--config", default="", help="a service configuration (its [tdoa] "
                        "section is used) or a TOML file with [gcc] / [tracker] tables; the "
                        "window, hop and band it does not set scale to the file's rate")
    parser.add_argument("--json", action="store_true", help="one JSON object per hop")
    parser.set_defaults(handler=_handler)

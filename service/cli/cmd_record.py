"""``aural-servo record --source sim|alsa|wav ... --seconds S --out FILE.wav``.

Writes what a frame source produces (stereo, column 0 = microphone 1) to an audio file: to make
test recordings, or to check a microphone. Prints one summary line (frames, peak, clipped
samples, overflows, dropped frames).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf
from pydantic import ValidationError

from service.cli.common import DefaultsHelpFormatter
from service.errors import ConfigError
from service.scene import PoseConfig
from service.sources import (
    AlsaSourceConfig,
    RoomConfig,
    SimSourceConfig,
    SourceConfig,
    WavSourceConfig,
    make_source,
)
from service.sources.base import SourceStats

SUBTYPES = ("PCM_16", "PCM_24", "PCM_32", "FLOAT")


@dataclass(frozen=True)
class Recording:
    """What ``record`` wrote: frames [samples], peak |x| [full scale], samples beyond +-1."""

    frames: int
    peak: float
    clipped: int
    stats: SourceStats


def record(config: SourceConfig, seconds: float, out: Path, subtype: str = "PCM_16") -> Recording:
    """Read ``seconds`` of audio from the source ``config`` names and write it to ``out``."""
    wanted = round(seconds * config.sample_rate)
    frames, peak, clipped = 0, 0.0, 0
    try:
        sink = sf.SoundFile(
            str(out), "w", samplerate=config.sample_rate, channels=2, subtype=subtype
        )
    except (sf.LibsndfileError, RuntimeError, OSError, ValueError, TypeError) as exc:
        # TypeError: soundfile's "no format specified" for a name without a known extension
        raise ConfigError(f"{out}: cannot write audio file ({exc})") from exc
    with sink, make_source(config) as source:
        while frames < wanted and (block := source.read()) is not None:
            samples = block.samples[: wanted - frames]
            peak = max(peak, float(np.max(np.abs(samples), initial=0.0)))
            clipped += int(np.count_nonzero(np.abs(samples) > 1.0))
            sink.write(samples)
            frames += samples.shape[0]
        stats = source.stats
    return Recording(frames, peak, clipped, stats)


def _device(value: str | None) -> str | int | None:
    return int(value) if value is not None and value.isdigit() else value


def config_from_args(args: argparse.Namespace) -> SourceConfig:
    """The typed source config the options describe (ConfigError if they are invalid)."""
    common = {"sample_rate": args.rate, "block_size": args.block}
    try:
        if args.source == "wav":
            if args.path is None:
                raise ConfigError("--source wav needs --path FILE")
            return WavSourceConfig(
                path=args.path, channels=tuple(args.channels), realtime=args.realtime, **common
            )
        if args.source == "alsa":
            return AlsaSourceConfig(
                device=_device(args.device),
                channels=tuple(args.channels),
                dtype=args.dtype,
                **common,
            )
        room = RoomConfig(rt60_s=args.rt60, absorption=args.absorption, max_order=args.max_order)
        sim = {
            "room": room,
            "snr_db": None if args.snr == "none" else float(args.snr),
            "identification_s": args.identification,
            "seed": args.seed,
            "realtime": args.realtime,
            "renderer": args.renderer,
        }
        if args.pose:
            sim["start_pose"] = PoseConfig(x=args.pose[0], y=args.pose[1], theta_deg=args.pose[2])
        return SimSourceConfig(**sim, **common)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ConfigError(f"invalid source option {where}: {first['msg']}") from exc
    except ValueError as exc:  # e.g. --snr not a number
        raise ConfigError(f"invalid source option: {exc}") from exc


def _handler(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise ConfigError("--seconds must be a positive number")
    done = record(config_from_args(args), args.seconds, args.out, args.subtype)
    s = done.stats
    print(
        f"wrote {args.out}: {done.frames} frames ({done.frames / args.rate:.3f} s) at "
        f"{args.rate} Hz, peak {done.peak:.3f}, clipped {done.clipped}, overflows "
        f"{s.overflows}, dropped {s.dropped_frames}"
    )
    return 0


def register(commands: argparse._SubParsersAction) -> None:
    p = commands.add_parser(
        "record",
        help="record a frame source (sim, alsa, wav) to a file",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--source", choices=["sim", "alsa", "wav"], required=True, help="what to read")
    p.add_argument("--seconds", type=float, required=True, help="length to record [s]")
    p.add_argument("--out", type=Path, required=True, help="output audio file (.wav, .flac)")
    p.add_argument("--subtype", choices=SUBTYPES, default="PCM_16", help="output sample format")
    p.add_argument("--rate", type=int, default=16000, help="sample rate [Hz]")
    p.add_argument("--block", type=int, default=320, help="block size [samples]")
    p.add_argument(
        "--channels",
        type=int,
        nargs=2,
        default=[0, 1],
        metavar=("MIC1", "MIC2"),
        help="wav/alsa: channel indices used as microphones 1 and 2",
    )
    p.add_argument("--realtime", action="store_true", help="wav/sim: pace at real time")
    _add_device_arguments(p)
    _add_sim_arguments(p)
    p.set_defaults(handler=_handler)


def _add_device_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--path", type=Path, help="wav: input audio file")
    p.add_argument("--device", help="alsa: device name or index (default: default input)")
    p.add_argument(
        "--dtype",
        choices=["int16", "int32", "float32"],
        default="int16",
        help="alsa: device sample format",
    )


def _add_sim_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--rt60",
        type=float,
        help="sim: reverberation time [s] (75/150/300 ms calibrated for the default room; "
        "default: anechoic, unless --absorption)",
    )
    p.add_argument(
        "--absorption",
        type=float,
        help="sim: wall energy absorption (the paper's gamma: 1 anechoic, 0.9, 0.8, 0.7; "
        "default: anechoic, unless --rt60)",
    )
    p.add_argument(
        "--max-order",
        type=int,
        help="sim: image-source order (default: where reflections reach -60 dB)",
    )
    p.add_argument("--snr", default="20", help="sim: sensor SNR [dB], or 'none'")
    p.add_argument(
        "--identification",
        type=float,
        default=2.0,
        help="sim: each source alone for this long first [s]",
    )
    p.add_argument(
        "--pose",
        type=float,
        nargs=3,
        metavar=("X", "Y", "THETA_DEG"),
        help="sim: mic-frame pose [m, m, deg] (default: the scene's start)",
    )
    p.add_argument("--seed", type=int, default=0, help="sim: random seed")
    p.add_argument(
        "--renderer", choices=["fast", "pyroomacoustics"], default="fast", help="sim: RIR renderer"
    )

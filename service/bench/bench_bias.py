"""``aural-servo bench bias``: how reverberation biases the static TDOA, per sample rate.

The microphones are held still at the Fig. 4 home and at small offsets from it along x; at
each pose the sources are identified, then the tracker runs ``seconds`` of all sources
together and the median tracked tau is compared with the true direct-path tau. Teaching takes
away the bias at the home; what moves the converged pose is how much the bias *changes* over
a few centimetres, so the figure of merit is its range over the offsets, next to how much the
true tau changes over the same offsets. Sample rates side by side in the same run; the GCC
window and hop keep their durations (128 ms / 32 ms) and the band goes to Nyquist.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

import numpy as np

from service.errors import ConfigError
from service.geometry import MicPair, ideal_tau
from service.lab import lab_refusal
from service.messages import FloatArray, Pose2D


@dataclass(frozen=True)
class BiasPoint:
    """One pose: true tau (n,) [s], median tracked minus true (n,) [s], robust spread (n,) [s]."""

    sample_rate: int
    offset_m: float
    true_tau: FloatArray
    bias: FloatArray
    spread: FloatArray


def measure(gamma: float, sample_rate: int, offset_m: float, seconds: float) -> BiasPoint:
    """Static bias at the Fig. 4 home moved by ``offset_m`` along x (seed 0)."""
    # imported here: the room simulation costs ~3 s of imports, which every command of the
    # CLI would pay when it registers this bench
    from service.experiments.setup import FIG4_HOME, Reverb, Setup
    from service.simulation.closed_loop import teach_home

    setup = Setup(reverb=Reverb(gamma=gamma), sample_rate=sample_rate)
    room = setup.room_config(seed=0)
    pose = Pose2D(FIG4_HOME.x + offset_m, FIG4_HOME.y, FIG4_HOME.theta)
    taught = teach_home(room, setup.tdoa(), pose, seconds)
    sources = np.array([s.position for s in room.sources])
    true = ideal_tau(pose, sources, MicPair(room.mic_spacing))
    return BiasPoint(sample_rate, offset_m, true, taught.tau_star - true, taught.tau_spread)


def _measure(args: tuple[float, int, float, float]) -> BiasPoint:
    return measure(*args)


def _print(points: list[BiasPoint], gamma: float, seconds: float, wall_s: float) -> None:
    print(f"static tau bias near the Fig. 4 home, gamma {gamma}, 3 white sources, SNR 20 dB, "
          f"median of {seconds:g} s per pose, offsets along x")
    print("rate [Hz] | offset [cm] | bias S1 S2 S3 [us] | spread S1 S2 S3 [us]")
    for p in points:
        bias = " ".join(f"{b * 1e6:6.2f}" for b in p.bias)
        spread = " ".join(f"{s * 1e6:5.2f}" for s in p.spread)
        print(f"{p.sample_rate:9d} | {p.offset_m * 100:11.1f} | {bias} | {spread}")
    print("rate [Hz] | bias range over the offsets S1 S2 S3 [us] | true tau range [us]")
    for rate in sorted({p.sample_rate for p in points}):
        mine = [p for p in points if p.sample_rate == rate]
        bias = np.array([p.bias for p in mine])
        true = np.array([p.true_tau for p in mine])
        spans = " ".join(f"{s * 1e6:6.2f}" for s in np.ptp(bias, axis=0))
        true_spans = " ".join(f"{s * 1e6:6.2f}" for s in np.ptp(true, axis=0))
        print(f"{rate:9d} | {spans} | {true_spans}")
    print(f"wall time {wall_s:.1f} s")


def _check(args: argparse.Namespace) -> None:
    if not 0.0 < args.gamma <= 1.0:
        raise ConfigError(f"--gamma must be in (0, 1], got {args.gamma}")
    if args.workers < 1 or args.seconds <= 0:
        raise ConfigError("--workers must be >= 1 and --seconds > 0")
    bad = [r for r in args.rates if not 8000 <= r <= 96000]
    if bad:
        raise ConfigError(f"--rates must be 8000 ... 96000 Hz, got {bad}")
    if any(abs(cm) > 50 for cm in args.offsets_cm):
        raise ConfigError("--offsets-cm must stay within 50 cm of the home")


def _handler(args: argparse.Namespace) -> int:
    if (refusal := lab_refusal("bench bias")) is not None:
        print(refusal, file=sys.stderr)
        return 1
    from service.experiments.campaign import execute

    _check(args)
    jobs = [(args.gamma, rate, cm / 100.0, args.seconds)
            for rate in args.rates for cm in args.offsets_cm]
    began = time.perf_counter()
    points = execute(_measure, jobs, args.workers, "bias")
    _print(points, args.gamma, args.seconds, time.perf_counter() - began)
    return 0


def register(benches: argparse._SubParsersAction) -> None:
    parser = benches.add_parser("bias", help="reverberation bias of the static tau per sample rate")
    parser.add_argument("--gamma", type=float, default=0.7, help="wall absorption (default 0.7)")
    parser.add_argument("--rates", type=int, nargs="+", default=[16000, 48000],
                        help="sample rates [Hz] (default: 16000 48000)")
    parser.add_argument("--offsets-cm", type=float, nargs="+", default=[0, 1, 2, 3, 5],
                        help="offsets from the home along x [cm] (default: 0 1 2 3 5)")
    parser.add_argument("--seconds", type=float, default=6.0,
                        help="all sources together per pose [s] (default 6)")
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    parser.set_defaults(handler=_handler)

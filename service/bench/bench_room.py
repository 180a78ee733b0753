"""``aural-servo bench room``: speed and accuracy of the simulated room's fast renderer.

For each RT60 it renders the default scene (3 sources, ``--sample-rate``, 16 kHz by default)
while the microphones move on every block, once with the fast renderer and once with the naive
one (rebuild the pyroomacoustics room and ``compute_rir()`` at every RIR update), side by side in
the same run, and prints their real-time factors (audio time / wall time, one process). It also
prints the relative L2 error of the fast RIRs against pyroomacoustics' own at the same poses.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np

from service.cli.common import checked_by, finite_float, positive_float, positive_int
from service.messages import Pose2D
from service.scene import DEFAULT_SCENE
from service.sources.config import RenderMethod, RoomConfig, SimSourceConfig


@dataclass(frozen=True)
class RoomBenchRow:
    rt60_s: float
    absorption: float
    max_order: int
    images_kept: int
    fast_rtf: float
    naive_rtf: float
    rir_error: float  # max over poses, mics and sources of ||h_fast - h_pra|| / ||h_pra||


def _moving_rtf(config: SimSourceConfig, seconds: float) -> float:
    """Real-time factor rendering ``seconds`` of audio while the pose changes every block."""
    from service.sources.sim_room import SimRoomSource  # scipy.signal: not at the CLI's start

    source = SimRoomSource(config)
    start = config.start_pose.to_pose()
    blocks = max(1, round(seconds * config.sample_rate / config.block_size))
    step = config.block_size / config.sample_rate  # [s] per block; 0.4 m/s, 0.5 rad/s
    began = time.perf_counter()
    for k in range(blocks):
        source.set_mic_pose(
            Pose2D(start.x + 0.4 * k * step, start.y + 0.2 * k * step, start.theta + 0.5 * k * step)
        )
        source.read()
    elapsed = time.perf_counter() - began
    return blocks * step / elapsed


def _pad(h: np.ndarray, n: int) -> np.ndarray:
    return np.pad(h, ((0, 0), (0, 0), (0, n - h.shape[2])))


def rir_error(config: SimSourceConfig, poses: list[Pose2D]) -> tuple[float, int]:
    """(max relative L2 error of fast vs pyroomacoustics RIRs, images kept by the fast one)."""
    from service.sources.fast_rir import FastRirs, PyroomacousticsRirs
    from service.sources.sim_room import SimRoomSource

    source = SimRoomSource(config)
    args = (
        tuple(config.room.size),
        source.source_positions,
        source.absorption,
        source.max_order,
        config.sample_rate,
        source.mics.speed_of_sound,
    )
    fast = FastRirs(*args, prune_energy=config.prune_energy)
    naive = PyroomacousticsRirs(*args)
    worst = 0.0
    for pose in poses:
        mics = source.mic_positions_3d(pose)
        h_fast, h_ref = fast.rirs(mics), naive.rirs(mics)
        n = max(h_fast.shape[2], h_ref.shape[2])
        diff = np.linalg.norm(_pad(h_fast, n) - _pad(h_ref, n), axis=2)
        worst = max(worst, float(np.max(diff / np.linalg.norm(h_ref, axis=2))))
    return worst, sum(fast.n_images)


def run(
    rt60s: list[float],
    seconds: float,
    naive_seconds: float,
    block: int,
    update_s: float,
    sample_rate: int = 16000,
) -> list[RoomBenchRow]:
    """One row per RT60 [s]; ``block`` [samples] at ``sample_rate`` [Hz]."""
    from service.sources.sim_room import SimRoomSource

    rows = []
    poses = [DEFAULT_SCENE.start.to_pose(), DEFAULT_SCENE.home.to_pose(), Pose2D(2.6, 1.4, 0.7)]
    for rt60 in rt60s:
        base = SimSourceConfig(
            room=RoomConfig(rt60_s=rt60),
            sample_rate=sample_rate,
            block_size=block,
            rir_update_s=update_s,
            identification_s=0.0,
        )
        fast_rtf = _moving_rtf(base, seconds)
        naive_rtf = _moving_rtf(
            base.model_copy(update={"renderer": RenderMethod.PYROOMACOUSTICS}), naive_seconds
        )
        error, kept = rir_error(base, poses)
        source = SimRoomSource(base)
        rows.append(
            RoomBenchRow(
                rt60, source.absorption, source.max_order, kept, fast_rtf, naive_rtf, error
            )
        )
    return rows


def _print(rows: list[RoomBenchRow], args: argparse.Namespace) -> None:
    every = max(1, int(args.update_s * args.sample_rate // args.block))
    print(
        f"simulated room: default scene, 3 sources, {args.sample_rate / 1000:g} kHz, "
        f"block {args.block} samples, moving every block, RIR update every {every} block(s) = "
        f"{every * args.block / args.sample_rate * 1e3:.0f} ms of audio, one process"
    )
    print(
        "RT60 [ms] | absorption | order | images kept | fast RTF | naive RTF | speed-up | "
        "RIR error vs pyroomacoustics"
    )
    for r in rows:
        print(
            f"{r.rt60_s * 1e3:9.0f} | {r.absorption:10.3f} | {r.max_order:5d} | "
            f"{r.images_kept:11d} | {r.fast_rtf:7.1f}x | {r.naive_rtf:8.2f}x | "
            f"{r.fast_rtf / r.naive_rtf:7.1f}x | {r.rir_error * 100:.2f} % "
            f"({20 * np.log10(r.rir_error):.0f} dB)"
        )


def _handler(args: argparse.Namespace) -> int:
    rows = run(
        args.rt60, args.seconds, args.naive_seconds, args.block, args.update_s, args.sample_rate
    )
    _print(rows, args)
    return 0


def register(benches: argparse._SubParsersAction) -> None:
    parser = benches.add_parser("room", help="simulated room: fast renderer vs naive rebuild")
    parser.add_argument(
        "--rt60",
        type=checked_by(RoomConfig, "rt60_s", finite_float),
        nargs="+",
        default=[0.075, 0.15, 0.3],
        help="reverberation times [s] (default: 0.075 0.15 0.3)",
    )
    parser.add_argument(
        "--seconds",
        type=positive_float,
        default=3.0,
        help="audio rendered by the fast renderer per RT60 [s]",
    )
    parser.add_argument(
        "--naive-seconds",
        type=positive_float,
        default=0.6,
        help="audio rendered by the naive renderer per RT60 [s]",
    )
    parser.add_argument("--block", type=checked_by(SimSourceConfig, "block_size", positive_int),
                        default=320, help="block size [samples]")
    parser.add_argument("--sample-rate", type=checked_by(SimSourceConfig, "sample_rate",
                                                         positive_int),
                        default=16000, help="sample rate of the room [Hz]")
    parser.add_argument("--update-s", type=checked_by(SimSourceConfig, "rir_update_s",
                                                      finite_float),
                        default=0.064, help="longest audio time between RIR updates [s]")
    parser.set_defaults(handler=_handler)

"""Recordings rendered in the simulated room for the daemon tests (imported by them)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import soundfile as sf

from service.home import HomeFile
from service.messages import Pose2D
from service.scene import PoseConfig
from service.sources import RoomConfig, SimSourceConfig
from service.sources.sim_room import SimRoomSource

IDENTIFY_S = 1.0

# A home taught in the default scene (its tau* rounded), for tests that only need a valid one.
SCENE_HOME = HomeFile(
    created_utc="2026-12-13T00:00:00Z",
    spacing_m=0.2,
    speed_of_sound=343.0,
    sample_rate=16000,
    tau_star_s=(4.99e-4, 5.1e-5, -2.7e-4),
    tau_spread_s=(1e-6,) * 3,
    condition_number=10.0,
)


def room_config(pose: Pose2D, **update) -> SimSourceConfig:
    start = PoseConfig(x=pose.x, y=pose.y, theta_deg=math.degrees(pose.theta))
    base = SimSourceConfig(
        room=RoomConfig(absorption=0.9),
        start_pose=start,
        identification_s=IDENTIFY_S,
        block_size=512,
    )
    return base.model_copy(update=update)


def render(
    config: SimSourceConfig, poses: list[tuple[float, Pose2D]], seconds: float
) -> np.ndarray:
    """(n, 2) float32 of ``seconds`` of audio; ``poses`` = [(from time [s], mic pose)]."""
    source = SimRoomSource(config)
    chunks = []
    while (block := source.read()) is not None and block.start_time < seconds:
        chunks.append(block.samples)
        upcoming = [p for t, p in poses if t <= block.start_time + block.n_frames / 16000]
        if upcoming:
            source.set_mic_pose(upcoming[-1])
    return np.concatenate(chunks)


def write_wav(path: Path, samples: np.ndarray, rate: int = 16000) -> Path:
    sf.write(path, samples, rate, subtype="FLOAT")
    return path

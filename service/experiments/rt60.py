"""Reverberation time measured on a simulated room impulse response (ISO 3382 style).

Schroeder backward integration gives the energy decay curve EDC(t) = int_t^inf h^2; a straight
line is fitted (least squares, in dB) between -5 dB and -25 dB (T20) or -35 dB (T30) and
extrapolated to -60 dB. The RIRs are the ones the simulated room renders
(``SimRoomSource.rirs``), so the figure is the reverberation the tracker actually hears.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from service.messages import FloatArray, Pose2D
from service.scene import PoseConfig
from service.sources.config import SimSourceConfig
from service.sources.fast_rir import Absorption
from service.sources.sim_room import SimRoomSource


@dataclass(frozen=True)
class DecayTimes:
    """T20 and T30 [s] (NaN when the decay does not reach the fit range) of one RIR set,
    averaged over microphones and sources; ``absorption`` and ``max_order`` as rendered."""

    t20_s: float
    t30_s: float
    absorption: Absorption
    max_order: int


def energy_decay_db(rir: FloatArray) -> FloatArray:
    """Schroeder EDC (len(rir),) [dB] re the total energy, from the first sample of ``rir``."""
    energy = np.cumsum(np.asarray(rir, dtype=float)[::-1] ** 2)[::-1]
    total = energy[0]
    if total <= 0:
        raise ValueError("the impulse response has no energy")
    return 10.0 * np.log10(np.maximum(energy / total, 1e-300))


def decay_time(
    rir: FloatArray, sample_rate: int, low_db: float = -5.0, high_db: float = -25.0
) -> float:
    """Time [s] for a 60 dB decay, from a line fitted to the EDC between ``low_db`` and
    ``high_db`` (e.g. -5 / -25 dB for T20); NaN if the EDC never falls to ``high_db``.

    The EDC starts at the direct path (the largest |h|), so the pre-delay does not count.
    """
    h = np.asarray(rir, dtype=float)
    edc = energy_decay_db(h[int(np.argmax(np.abs(h))):])
    inside = np.nonzero((edc <= low_db) & (edc >= high_db))[0]
    if edc[-1] > high_db or inside.size < 2:
        return math.nan
    t = inside / sample_rate
    slope = np.polyfit(t, edc[inside], 1)[0]  # [dB/s], negative
    return float(-60.0 / slope) if slope < 0 else math.nan


def room_decay_times(config: SimSourceConfig, pose: Pose2D) -> DecayTimes:
    """T20 / T30 of the RIRs from every source to both microphones at mic-frame ``pose``."""
    start = PoseConfig(x=pose.x, y=pose.y, theta_deg=math.degrees(pose.theta))
    room = SimRoomSource(config.model_copy(update={"start_pose": start, "snr_db": None}))
    rirs = room.rirs.reshape(-1, room.rirs.shape[-1])
    fs = config.sample_rate
    t20 = [decay_time(h, fs, -5.0, -25.0) for h in rirs]
    t30 = [decay_time(h, fs, -5.0, -35.0) for h in rirs]
    nan_mean = lambda v: float(np.mean(v)) if np.all(np.isfinite(v)) else math.nan  # noqa: E731
    return DecayTimes(nan_mean(t20), nan_mean(t30), room.absorption, room.max_order)

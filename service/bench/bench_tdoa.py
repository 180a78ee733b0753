"""``aural-servo bench tdoa``: the streaming TDOA tracker against plain GCC-PHAT and pra SRP-PHAT.

Rooms are pyroomacoustics shoeboxes 4.55 x 3.55 x 2.5 m, d = 0.2 m, white-noise sources at
20 dB SNR, RT60 ~ 0 / 75 / 150 / 300 ms (energy absorption 1.0 / 0.789 / 0.504 / 0.291 with
image orders 0 / 16 / 31 / 40). Each layout: every source alone in turn (identification), then
all together. Figures per method, measured side by side on the same hops: share of hops where
every source's tau is within one sample (62.5 us) of its direct-path truth with the right
identity (the baselines get an oracle identity: the best per-hop matching), inlier RMSE [us],
identity switches (tracker), and per-hop compute time median / p99 [ms].

The moving case rotates the array at 20 deg/s while it translates at 0.2 m/s. pyroomacoustics
has no moving receiver, so the signal is synthesised block by block: the direct path and the
reflections up to order 3 are recomputed every hop at the current pose and crossfaded, the
later tail is that of the start pose (diffuse enough not to carry a direction).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Callable

import numpy as np
import pyroomacoustics as pra
from scipy.optimize import linear_sum_assignment
from scipy.signal import fftconvolve

from service.dsp.config import GccPhatConfig
from service.dsp.gcc_phat import GccPhat
from service.messages import AudioBlock
from service.tracking.config import TdoaConfig
from service.tracking.tracker import TdoaTracker

FS = 16000
C = 343.0
D = 0.2
ROOM = (4.55, 3.55, 2.5)
RT60 = {0: (1.0, 0), 75: (0.789, 16), 150: (0.504, 31), 300: (0.291, 40)}
SAMPLE = 1.0 / FS
MOVING_EARLY_ORDER = 3


@dataclasses.dataclass(frozen=True)
class Layout:
    """One random scene: array centre (3,) [m], axis angle [rad], sources (n, 3) [m]."""

    centre: np.ndarray
    theta: float
    sources: np.ndarray


def mic_xyz(centre: np.ndarray, theta: float) -> np.ndarray:
    """(3, 2) positions: column 0 microphone 1 at +d/2 along the axis, column 1 microphone 2."""
    axis = np.array([math.cos(theta), math.sin(theta), 0.0]) * D / 2
    return np.column_stack((centre + axis, centre - axis))


def true_taus(mics: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """Direct-path tau = (|S - M2| - |S - M1|) / c (n,) [s]."""
    d1 = np.linalg.norm(sources - mics[:, 0], axis=1)
    d2 = np.linalg.norm(sources - mics[:, 1], axis=1)
    return (d2 - d1) / C


def random_layout(rng: np.random.Generator, n_src: int, centre_box: tuple) -> Layout:
    """Array in ``centre_box`` ((x0, x1), (y0, y1)), sources 1-2 m away, >= 2 samples apart."""
    while True:
        centre = np.array([rng.uniform(*centre_box[0]), rng.uniform(*centre_box[1]), 1.2])
        theta = rng.uniform(-math.pi, math.pi)
        srcs = []
        for _ in range(200):
            az, r = rng.uniform(-math.pi, math.pi), rng.uniform(1.0, 2.0)
            p = centre + np.array([r * math.cos(az), r * math.sin(az), 0.0])
            p[2] = rng.uniform(1.0, 1.8)
            if np.all(p[:2] >= 0.35) and np.all(p[:2] <= np.array(ROOM[:2]) - 0.35):
                srcs.append(p)
            if len(srcs) == n_src:
                break
        if len(srcs) < n_src:
            continue
        sources = np.array(srcs)
        taus = np.sort(true_taus(mic_xyz(centre, theta), sources))
        if np.all(np.diff(taus) >= 2 * SAMPLE):
            return Layout(centre, theta, sources)


def _room(rt60: int, mics: np.ndarray, sources: np.ndarray, order: int | None = None):
    e_abs, max_order = RT60[rt60]
    room = pra.ShoeBox(list(ROOM), fs=FS, materials=pra.Material(e_abs),
                       max_order=max_order if order is None else min(order, max_order))
    for s in sources:
        room.add_source(s)
    room.add_microphone_array(mics)
    room.compute_rir()
    return room


def _pad(rir: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(n)
    out[: min(n, rir.size)] = rir[:n]
    return out


def schedule(n_src: int, t_id: float, t_mix: float, rng: np.random.Generator) -> np.ndarray:
    """Source signals (n_src, n) at unit variance: source i alone in segment i, then all."""
    n_id, n_mix = int(t_id * FS), int(t_mix * FS)
    sig = np.zeros((n_src, n_src * n_id + n_mix))
    for i in range(n_src):
        sig[i, i * n_id : (i + 1) * n_id] = rng.standard_normal(n_id)
        sig[i, n_src * n_id :] = rng.standard_normal(n_mix)
    return sig


def finish(wet: np.ndarray, mix_start: int, rng: np.random.Generator) -> np.ndarray:
    """Add white noise 20 dB under the mixture's power; scale to 0.5 peak; (n, 2) float32."""
    power = np.mean(wet[:, mix_start:] ** 2)
    noisy = wet + rng.standard_normal(wet.shape) * math.sqrt(power / 100.0)
    return (0.5 * noisy / np.abs(noisy).max()).T.astype(np.float32)


def static_signal(layout: Layout, rt60: int, t_id: float, t_mix: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Stereo recording (n, 2) of the identification schedule in a static room."""
    room = _room(rt60, mic_xyz(layout.centre, layout.theta), layout.sources)
    sig = schedule(len(layout.sources), t_id, t_mix, rng)
    wet = np.zeros((2, sig.shape[1]))
    for m in range(2):
        for s in range(len(layout.sources)):
            wet[m] += fftconvolve(sig[s], room.rir[m][s])[: sig.shape[1]]
    return finish(wet, len(layout.sources) * int(t_id * FS), rng)

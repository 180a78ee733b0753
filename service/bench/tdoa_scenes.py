"""Scenes of ``aural-servo bench tdoa``: random layouts in a pyroomacoustics shoebox and the
stereo recordings of the identification schedule, with the array still or moving.

Rooms are 4.55 x 3.55 x 2.5 m, d = 0.2 m, white-noise sources at 20 dB SNR, RT60 ~ 0 / 75 /
150 / 300 ms (energy absorption 1.0 / 0.789 / 0.504 / 0.291 with image orders 0 / 16 / 31 /
40). pyroomacoustics has no moving receiver, so the moving recording is synthesised block by
block: the direct path and the reflections up to order 3 are recomputed every hop at the
current pose and crossfaded, the later tail is that of the start pose (diffuse enough not to
carry a direction).

Anechoic rooms are rendered with ``ANECHOIC_FRAC_DELAY_TAPS`` = 1281-tap fractional delays
instead of pyroomacoustics' 81: the short windowed sinc bends the cross-spectrum's phase in
the top 5 % of the band by 0.05-0.2 rad (docs/tracking.md, "Precision"), an error of the
simulator that a real pair of microphones does not have, and it was the floor of the
1-source precision (RMSE 0.64 us with 81 taps, 0.20 with 321, 0.15 with 641, 0.11 with 1281
against a per-frame CRB of 0.108 us). Reverberant rooms keep 81 taps: the cost grows with
taps x images, and their reverberation bias is microseconds.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Callable, Iterator

import numpy as np

FS = 16000  # default sample rate [Hz]; ``--sample-rate`` renders at another
C = 343.0
D = 0.2
ROOM = (4.55, 3.55, 2.5)
RT60 = {0: (1.0, 0), 75: (0.789, 16), 150: (0.504, 31), 300: (0.291, 40)}
TOLERANCE_S = 1.0 / 16000  # one sample at 16 kHz (62.5 us): the "right tau", any rate
MOVING_EARLY_ORDER = 3
ANECHOIC_FRAC_DELAY_TAPS = 1281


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
        if np.all(np.diff(taus) >= 2 * TOLERANCE_S):
            return Layout(centre, theta, sources)


def _room(rt60: int, mics: np.ndarray, sources: np.ndarray, order: int | None = None,
          fs: int = FS):
    import pyroomacoustics as pra  # ~1.5 s of imports: not at the start of every command

    e_abs, max_order = RT60[rt60]
    room = pra.ShoeBox(list(ROOM), fs=fs, materials=pra.Material(e_abs),
                       max_order=max_order if order is None else min(order, max_order))
    for s in sources:
        room.add_source(s)
    room.add_microphone_array(mics)
    # the direct path only: an exact delay is cheap (module docstring)
    exact = _frac_delay_taps(ANECHOIC_FRAC_DELAY_TAPS) if max_order == 0 else None
    with exact or contextlib.nullcontext():
        room.compute_rir()
    return room


@contextlib.contextmanager
def _frac_delay_taps(taps: int) -> Iterator[None]:
    """pyroomacoustics' fractional-delay length (a global constant) set for one rendering."""
    import pyroomacoustics as pra

    before = pra.constants.get("frac_delay_length")
    pra.constants.set("frac_delay_length", taps)
    try:
        yield
    finally:
        pra.constants.set("frac_delay_length", before)


def _pad(rir: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(n)
    out[: min(n, rir.size)] = rir[:n]
    return out


def schedule(n_src: int, t_id: float, t_mix: float, rng: np.random.Generator,
             fs: int = FS) -> np.ndarray:
    """Source signals (n_src, n) at unit variance: source i alone in segment i, then all."""
    n_id, n_mix = int(t_id * fs), int(t_mix * fs)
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
                  rng: np.random.Generator, fs: int = FS) -> np.ndarray:
    """Stereo recording (n, 2) of the identification schedule in a static room."""
    from scipy.signal import fftconvolve  # ~1 s of imports: not at every command's start

    room = _room(rt60, mic_xyz(layout.centre, layout.theta), layout.sources, fs=fs)
    sig = schedule(len(layout.sources), t_id, t_mix, rng, fs)
    wet = np.zeros((2, sig.shape[1]))
    for m in range(2):
        for s in range(len(layout.sources)):
            wet[m] += fftconvolve(sig[s], room.rir[m][s])[: sig.shape[1]]
    return finish(wet, len(layout.sources) * int(t_id * fs), rng)


def _pose_at(layout: Layout, t: float, velocity: np.ndarray, omega: float) -> tuple:
    return layout.centre + velocity * t, layout.theta + omega * t


def moving_signal(layout: Layout, rt60: int, t_id: float, t_mix: float, rng: np.random.Generator,
                  speed: float, omega: float,
                  fs: int = FS) -> tuple[np.ndarray, Callable[[float], tuple]]:
    """Stereo recording (n, 2) with the array static during identification and moving (speed
    [m/s] towards the room centre, omega [rad/s]) during the mix; plus pose(t) [s] of the mix."""
    from scipy.signal import fftconvolve

    n_src = len(layout.sources)
    mix0 = n_src * int(t_id * fs)
    to_centre = np.array([ROOM[0] / 2, ROOM[1] / 2, 1.2]) - layout.centre
    to_centre[2] = 0.0
    velocity = speed * to_centre / max(np.linalg.norm(to_centre), 1e-9)
    sig = schedule(n_src, t_id, t_mix, rng, fs)
    n = sig.shape[1]
    mics0 = mic_xyz(layout.centre, layout.theta)
    full = _room(rt60, mics0, layout.sources, fs=fs).rir
    early0 = _room(rt60, mics0, layout.sources, MOVING_EARLY_ORDER, fs).rir
    length = max(r.size for m in full for r in m)
    wet = np.zeros((2, n))
    for m in range(2):
        for s in range(n_src):
            late = _pad(full[m][s], length) - _pad(early0[m][s], length)
            wet[m] += fftconvolve(sig[s], late)[:n]
    hop = round(512 * fs / FS)  # 32 ms
    prev = None
    for start in range(0, n, hop):
        t = max(0.0, (start - mix0) / fs)
        centre, theta = _pose_at(layout, t, velocity, omega)
        early = _room(rt60, mic_xyz(centre, theta), layout.sources, MOVING_EARLY_ORDER,
                      fs).rir
        stop = min(n, start + hop)
        w = np.linspace(0.0, 1.0, stop - start, endpoint=False)
        for m in range(2):
            for s in range(n_src):
                cur = _segment(sig[s], early[m][s], start, stop)
                old = cur if prev is None else _segment(sig[s], prev[m][s], start, stop)
                wet[m, start:stop] += (1 - w) * old + w * cur
        prev = early
    return finish(wet, mix0, rng), lambda t: _pose_at(layout, t, velocity, omega)


def _segment(x: np.ndarray, h: np.ndarray, start: int, stop: int) -> np.ndarray:
    """(x * h)[start:stop] by direct convolution."""
    lo = start - h.size + 1
    seg = x[max(lo, 0) : stop]
    if lo < 0:
        seg = np.concatenate((np.zeros(-lo), seg))
    return np.convolve(seg, h, mode="valid")

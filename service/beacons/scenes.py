"""Beacon scenes for the laboratory, rendered with rir-generator (Habets' image method; the
``lab`` extra), independent of pyroomacoustics.

A scene: a shoebox room of RT60 0-450 ms; ``n_beacons`` loudspeakers 0.8-1.8 m high looping
their codes at levels within +-6 dB, each player with its own start phase and clock (+-100
ppm); one talker (speech-like noise, ``service.sources.signals``) 6 dB below the beacons'
mean level; a microphone pair (d = 0.2 m) 0.35 m above the floor, driving at 0.1-0.2 m/s and
turning at 0.2-0.5 rad/s the whole time; white noise 20 dB below the beacons at the
microphones.

The moving array is rendered as three parts per source and microphone:

- the direct path exactly, sample by sample: the code evaluated at the emission time
  t - r(t) / c (a table of the code upsampled 32 times, linearly interpolated: errors
  ~75 dB down) with gain 1 / r(t), so delay, TDOA and Doppler are those of the motion;
- early reflections (image orders 1-3) from the image method at poses every 0.1 s,
  cross-faded linearly between poses (a linear interpolation of the time-varying response);
- the late part (orders above 3) at the starting pose: diffuse, it changes little over the
  ~0.8 m the array travels, and is the costly part of the image method.

The talker is rendered with its full response at the starting pose (it is interference).
The truth is the direct path's TDOA at any instant (``BeaconRecording.tau_at``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from service.beacons.codes import LoopedCode, beacon_code
from service.beacons.config import BeaconsConfig
from service.bench.room_renderers import RoomShape
from service.errors import ConfigError
from service.geometry import SPEED_OF_SOUND
from service.sources.signals import SpeechLikeNoise, make_signal

FloatArray = npt.NDArray[np.float64]

MIC_HEIGHT_M = 0.35
SPACING_M = 0.2
EARLY_ORDER = 3  # image orders rendered per pose
POSE_STEP_S = 0.1


@dataclass(frozen=True)
class BeaconScene:
    """Geometry and players of one scene (SI units; positions (x, y, z) [m])."""

    room_m: tuple[float, float, float]
    rt60_s: float
    beacons_m: tuple[tuple[float, float, float], ...]
    levels_db: tuple[float, ...]  # each beacon's level relative to the mean [dB]
    clocks_ppm: tuple[float, ...]  # each player's clock error [ppm]
    phases: tuple[float, ...]  # each player's start phase [code periods, 0-1]
    talker_m: tuple[float, float, float]
    start_m: tuple[float, float]  # array centre at t = 0 [m]
    heading_rad: float  # direction of x_M (towards microphone 1) at t = 0 [rad]
    velocity_m_s: tuple[float, float]
    yaw_rate_rad_s: float
    duration_s: float
    seed: int
    talker_db: float = -6.0
    snr_db: float = 20.0
    room: RoomShape | None = None  # a room of ``service.bench.room_renderers``; None: shoebox

    def mics_at(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(len(t), 3) positions of microphones 1 and 2 at times ``t`` [s]."""
        theta = self.heading_rad + self.yaw_rate_rad_s * t
        cx = self.start_m[0] + self.velocity_m_s[0] * t
        cy = self.start_m[1] + self.velocity_m_s[1] * t
        half = SPACING_M / 2
        z = np.full_like(t, MIC_HEIGHT_M)
        m1 = np.stack([cx + half * np.cos(theta), cy + half * np.sin(theta), z], axis=1)
        m2 = np.stack([cx - half * np.cos(theta), cy - half * np.sin(theta), z], axis=1)
        return m1, m2


def random_scene(seed: int, rt60_s: float, n_beacons: int = 4, duration_s: float = 4.0,
                 room_m: tuple[float, float, float] | None = None) -> BeaconScene:
    """A scene drawn from ``seed``: the room (4-7 x 3.5-6 x 2.5-3.2 m unless given), the
    beacons >= 0.4 m from the walls and >= 1 m from the array's path, the path inside the
    room's central part."""
    rng = np.random.default_rng([seed, round(rt60_s * 1000), n_beacons])
    room = room_m or (rng.uniform(4, 7), rng.uniform(3.5, 6), rng.uniform(2.5, 3.2))
    speed, direction = rng.uniform(0.1, 0.2), rng.uniform(0, 2 * np.pi)
    velocity = (speed * math.cos(direction), speed * math.sin(direction))
    travel = np.array(velocity) * duration_s
    low = np.array([1.0, 1.0]) - np.minimum(travel, 0)
    high = np.array(room[:2]) - 1.0 - np.maximum(travel, 0)
    start = rng.uniform(low, high)
    path = start + np.linspace(0, 1, 9)[:, None] * travel
    beacons: list[tuple[float, float, float]] = []
    while len(beacons) < n_beacons:
        xy = rng.uniform([0.4, 0.4], [room[0] - 0.4, room[1] - 0.4])
        if np.min(np.hypot(*(path - xy).T)) >= 1.0:
            beacons.append((float(xy[0]), float(xy[1]), float(rng.uniform(0.8, 1.8))))
    while True:
        talker = rng.uniform([0.4, 0.4], [room[0] - 0.4, room[1] - 0.4])
        if np.min(np.hypot(*(path - talker).T)) >= 0.8:
            break
    return BeaconScene(
        room_m=tuple(float(v) for v in room),  # type: ignore[arg-type]
        rt60_s=rt60_s,
        beacons_m=tuple(beacons),
        levels_db=tuple(float(v) for v in rng.uniform(-6, 6, n_beacons)),
        clocks_ppm=tuple(float(v) for v in rng.uniform(-100, 100, n_beacons)),
        phases=tuple(float(v) for v in rng.uniform(0, 1, n_beacons)),
        talker_m=(float(talker[0]), float(talker[1]), float(rng.uniform(1.2, 1.7))),
        start_m=(float(start[0]), float(start[1])),
        heading_rad=float(rng.uniform(-np.pi, np.pi)),
        velocity_m_s=velocity,
        yaw_rate_rad_s=float(rng.choice([-1, 1]) * rng.uniform(0.2, 0.5)),
        duration_s=duration_s,
        seed=seed,
    )


def room_scene(seed: int, rt60_s: float, room: RoomShape, n_beacons: int = 4,
               duration_s: float = 4.0) -> BeaconScene:
    """A scene drawn from ``seed`` in ``room`` (furnished, any floor polygon), as
    ``random_scene`` draws one in a shoebox: beacons, talker and the array's path 0.3 m clear
    of walls and furniture, every beacon in sight of the microphones all along the path."""
    rng = np.random.default_rng([seed, round(rt60_s * 1000), n_beacons, 0xF0])
    dims = room.dims()
    for _ in range(2000):
        base = random_scene(int(rng.integers(1 << 30)), rt60_s, n_beacons, duration_s,
                            (float(dims[0]), float(dims[1]), float(dims[2])))
        scene = dataclasses.replace(base, seed=seed, room=room)
        t = np.linspace(0.0, duration_s, 9)
        m1, m2 = scene.mics_at(t)
        beacons = np.array(scene.beacons_m)
        if room.is_free(np.vstack([m1, m2]), 0.3) and room.is_free(beacons, 0.3) and \
                room.is_free(np.array([scene.talker_m]), 0.3) and \
                all(room.sight_line_clear(m, b) for m in (*m1, *m2) for b in beacons):
            return scene
    raise ConfigError(f"no beacon scene fits room {room.name}")


@dataclass(frozen=True)
class BeaconRecording:
    """A rendered scene: ``audio`` (n, 2) float32 [full scale], column 0 microphone 1."""

    scene: BeaconScene
    audio: npt.NDArray[np.float32]
    sample_rate: int

    def tau_at(self, t: npt.ArrayLike) -> FloatArray:
        """(len(t), n_beacons) direct-path TDOA [s] at times ``t`` [s], positive when the
        source is nearer microphone 1."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        m1, m2 = self.scene.mics_at(t)
        out = np.empty((t.size, len(self.scene.beacons_m)))
        for k, s in enumerate(self.scene.beacons_m):
            out[:, k] = (np.linalg.norm(m2 - s, axis=1) - np.linalg.norm(m1 - s, axis=1))
        return out / SPEED_OF_SOUND


def _rir(scene: BeaconScene, fs: int, source: tuple[float, float, float], mics: FloatArray,
         order: int, n_samples: int) -> FloatArray:
    """(n_samples, n_mics) image-method response (rir-generator, no high-pass)."""
    import rir_generator  # the lab extra: imported where rendering needs it

    return np.asarray(rir_generator.generate(
        c=SPEED_OF_SOUND, fs=fs, r=mics, s=source, L=scene.room_m,
        reverberation_time=scene.rt60_s, nsample=n_samples, order=order, hp_filter=False,
    ))


def unknown_signal(index: int, config: BeaconsConfig, fs: int, duration_s: float) -> FloatArray:
    """(n,) white noise in ``config``'s band, RMS 1, longer than ``duration_s`` [s]: looped
    it never repeats within a scene, an unknown signal in the codes' place."""
    n = 1 << math.ceil(math.log2(duration_s * fs + 1))
    spectrum = np.fft.rfft(np.random.default_rng([index, 0x0ACE]).standard_normal(n))
    freqs = np.fft.rfftfreq(n, 1 / fs)
    spectrum[(freqs < config.band_hz[0]) | (freqs > config.band_hz[1])] = 0
    signal = np.fft.irfft(spectrum, n)
    return signal / np.sqrt(np.mean(signal**2))


def render(scene: BeaconScene, config: BeaconsConfig, fs: int,
           unknown: bool = False) -> BeaconRecording:
    """The two microphones' signals for ``scene`` with ``config``'s codes at ``fs`` [Hz]; with
    ``unknown``, each loudspeaker plays band-limited noise that never repeats instead
    (``unknown_signal``), the paper's setting, for comparison."""
    from scipy.signal import fftconvolve  # ~1 s of imports: not at every command's start

    n = round(scene.duration_s * fs)
    t = np.arange(n) / fs
    m1, m2 = scene.mics_at(t)
    if scene.room is not None:
        return _render_in_room(scene, config, fs, unknown, m1, m2)
    mics_t = (m1, m2)
    reverberant = scene.rt60_s > 0
    late_len = max(round(scene.rt60_s * fs), 1)
    early_len = round(0.08 * fs)
    pose_times = np.arange(0.0, scene.duration_s + POSE_STEP_S, POSE_STEP_S)
    p1, p2 = scene.mics_at(pose_times)
    out = np.zeros((n, 2))
    for k, (source, player) in enumerate(zip(scene.beacons_m,
                                             _played(scene, config, fs, unknown),
                                             strict=True)):
        gain = 10 ** (scene.levels_db[k] / 20)
        played = gain * player.generate(n)  # at the loudspeaker
        for m in range(2):
            r = np.linalg.norm(mics_t[m] - source, axis=1)
            emitted = (t - r / SPEED_OF_SOUND) * fs
            out[:, m] += gain * player.at(emitted) / (4 * np.pi * r)
        if not reverberant:
            continue
        start = np.stack([p1[0], p2[0]])
        late = _rir(scene, fs, source, start, -1, late_len) - \
            _rir(scene, fs, source, start, EARLY_ORDER, late_len)
        out += fftconvolve(played[:, None], late, axes=0)[:n]
        out += _early_crossfaded(scene, fs, source, played, p1, p2, pose_times, early_len)
    talker_mics = np.stack([m1[0], m2[0]])
    h_talker = (_rir(scene, fs, scene.talker_m, talker_mics, -1, late_len) if reverberant
                else _rir(scene, fs, scene.talker_m, talker_mics, 0, round(0.02 * fs)))
    return _finish(scene, out, h_talker, fs)


def _played(scene: BeaconScene, config: BeaconsConfig, fs: int,
            unknown: bool) -> list[LoopedCode]:
    """Each loudspeaker's player (its code, or ``unknown_signal``), phase and clock."""
    return [LoopedCode(unknown_signal(k, config, fs, scene.duration_s) if unknown
                       else beacon_code(k, config, fs), scene.phases[k], scene.clocks_ppm[k])
            for k in range(len(scene.beacons_m))]


def _finish(scene: BeaconScene, out: FloatArray, h_talker: FloatArray,
            fs: int) -> BeaconRecording:
    """The recording: the beacons' sound ``out`` (n, 2), the talker through ``h_talker``
    (taps, 2) at ``talker_db`` re the beacons' mean, white noise at ``snr_db``."""
    from scipy.signal import fftconvolve

    n = out.shape[0]
    beacon_power = float(np.mean(out**2))
    rng = np.random.default_rng([scene.seed, 7])
    talker = make_signal(SpeechLikeNoise(level_db=-20.0), fs, scene.seed, 99).generate(n)
    heard = fftconvolve(talker[:, None], h_talker, axes=0)[:n]
    # the talker's level: 6 dB below the beacons' mean, each measured at the microphones
    heard *= math.sqrt(beacon_power / len(scene.beacons_m) / np.mean(heard**2)) * \
        10 ** (scene.talker_db / 20)
    out += heard
    out += rng.standard_normal((n, 2)) * math.sqrt(beacon_power) * 10 ** (-scene.snr_db / 20)
    out *= 0.3 / np.max(np.abs(out))
    return BeaconRecording(scene, out.astype(np.float32), fs)


def _early_crossfaded(scene: BeaconScene, fs: int, source: tuple[float, float, float],
                      played: FloatArray, p1: FloatArray, p2: FloatArray,
                      pose_times: FloatArray, length: int) -> FloatArray:
    """(n, 2) early reflections (orders 1..EARLY_ORDER) of ``played``, the response at pose i
    weighted by a triangle peaking at ``pose_times[i]``."""
    from scipy.signal import fftconvolve
    n = played.size
    out = np.zeros((n, 2))
    step = round(POSE_STEP_S * fs)
    for i, centre_s in enumerate(pose_times):
        mics = np.stack([p1[i], p2[i]])
        h = _rir(scene, fs, source, mics, EARLY_ORDER, length) - \
            _rir(scene, fs, source, mics, 0, length)
        centre = round(centre_s * fs)
        lo, hi = max(centre - step, 0), min(centre + step, n)
        if lo >= hi:
            continue
        src_lo = max(lo - length, 0)
        seg = fftconvolve(played[src_lo:hi, None], h, axes=0)[lo - src_lo:hi - src_lo]
        weight = 1 - np.abs(np.arange(lo, hi) - centre) / step
        out[lo:hi] += seg * weight[:, None]
    return out


def _render_in_room(scene: BeaconScene, config: BeaconsConfig, fs: int, unknown: bool,
                    m1: FloatArray, m2: FloatArray) -> BeaconRecording:
    """``render`` in ``scene.room`` by its renderer (``room_renderers.render``: the early
    response recomputed along the path and crossfaded, the late part of the start pose); the
    talker through the start pose's whole response."""
    from service.bench.room_renderers import render as render_room
    from service.bench.room_renderers import rirs

    assert scene.room is not None
    n = m1.shape[0]
    players = _played(scene, config, fs, unknown)
    signals = np.array([10 ** (scene.levels_db[k] / 20) * p.generate(n)
                        for k, p in enumerate(players)])
    wet, _ = render_room(scene.room, scene.rt60_s, np.array(scene.beacons_m), signals,
                         lambda i: np.stack([m1[min(i, n - 1)], m2[min(i, n - 1)]], axis=1),
                         (0, n), fs)
    start = np.stack([m1[0], m2[0]], axis=1)
    h_talker = rirs(scene.room, scene.rt60_s, start, np.array([scene.talker_m]), fs)
    taps = max(h.size for h in (h_talker[0][0], h_talker[1][0]))
    talker = np.stack([np.pad(h_talker[m][0], (0, taps - h_talker[m][0].size))
                       for m in range(2)], axis=1)
    return _finish(scene, wet.T, talker, fs)

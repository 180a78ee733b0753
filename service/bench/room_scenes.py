"""The scene corpus of ``aural-servo bench rooms``: robot-height scenes in the rooms of
``room_renderers``, a tuning set and a held-out set (other rooms, layouts and seeds).

A scene: a pair d = 0.2 m at 0.3-0.5 m above the floor, three sources at 0.8-1.8 m, 1.0-2.2 m
away (horizontally), levels within +-6 dB of each other, each source white, pink or
speech-like noise, 20 dB SNR. The recording follows the identification protocol (each source
alone for ``t_id`` in order, then all together); the joint part is static for ``static_s[0]``,
then the array drives and turns for ``moving_s`` (speed and turn rate rise and fall as
sin^2, peaks 0.1-0.2 m/s and 0.3-0.5 rad/s), then it is static for ``static_s[1]``. One source
is muted for 1-2 s, starting within the motion. Every scene keeps its sources >= 2 samples
apart in tau along the whole path, the microphones >= 0.3 m from walls and furniture all along
the path, the sources >= 0.6 m from the array, and every
microphone's sight line to every source clear of furniture.

Scenes are drawn deterministically from their seed; their recordings are cached as .npz in
the cache directory, named by a hash of the scene (the pra-hybrid ray tracing draws its rays
from an unseeded generator, so a fresh cache renders another tail of the same statistics).
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import json
import math
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import numpy.typing as npt

from service.bench.room_renderers import Furniture, Renderer, RoomShape, render
from service.bench.tdoa_scenes import FS, TOLERANCE_S, finish, mic_xyz, true_taus
from service.errors import ConfigError

FloatArray = npt.NDArray[np.float64]
CORPUS_VERSION = 2  # part of every cache key: bump when rendering changes
RT60_MS = (0, 150, 300, 450)
N_SOURCES = 3


class SignalKind(enum.Enum):
    """What a source plays."""

    WHITE = "white"
    PINK = "pink"
    SPEECH = "speech"  # band-shaped noise, syllable-rate modulation, pauses


def source_signal(kind: SignalKind, n: int, rng: np.random.Generator, fs: int = FS
                  ) -> FloatArray:
    """(n,) samples at unit RMS over the whole signal."""
    white = rng.standard_normal(n)
    if kind is SignalKind.WHITE:
        return white
    spec = np.fft.rfft(white)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    if kind is SignalKind.PINK:
        spec *= 1.0 / np.sqrt(np.maximum(f, 50.0))
        x = np.fft.irfft(spec, n)
        return x / np.sqrt(np.mean(x**2))
    # speech-like: three formant-like bands over a 1/f tilt, 3-6 Hz syllables, pauses
    shape = np.zeros_like(f)
    for lo, hi, bw in ((300, 800, 150), (900, 2200, 250), (2300, 3500, 400)):
        fc = rng.uniform(lo, hi)
        shape += np.exp(-0.5 * ((f - fc) / bw) ** 2)
    shape = (shape + 0.05) / np.sqrt(np.maximum(f, 100.0) / 100.0)
    shape[f < 80.0] = 0.0
    x = np.fft.irfft(spec * shape, n)
    t = np.arange(n) / fs
    rate = rng.uniform(3.0, 6.0)
    envelope = np.sin(np.pi * rate * t + rng.uniform(0, np.pi)) ** 2
    pos = 0
    while pos < n:  # 0.15-0.5 s pauses every 0.8-2.5 s
        pos += int(rng.uniform(0.8, 2.5) * fs)
        envelope[pos : pos + int(rng.uniform(0.15, 0.5) * fs)] = 0.0
        pos += int(0.5 * fs)
    x *= 0.2 + envelope  # a breath of noise under the syllables: the floor of a pause
    return x / np.sqrt(np.mean(x**2))


@dataclasses.dataclass(frozen=True)
class Scene:
    """One scene (all positions in the room frame [m], times from the stream start [s])."""

    set_name: str
    room: RoomShape
    rt60_ms: int
    seed: int
    centre: tuple[float, float, float]  # array centre at the start
    theta: float  # array axis (microphone 1 side) at the start [rad]
    sources: tuple[tuple[float, float, float], ...]
    levels_db: tuple[float, ...]
    kinds: tuple[SignalKind, ...]
    velocity: tuple[float, float]  # peak velocity [m/s]
    omega: float  # peak turn rate [rad/s]
    mute: tuple[int, float, float]  # (source, start [s], duration [s])
    t_id: float
    static_s: tuple[float, float]
    moving_s: float

    @property
    def mix_start_s(self) -> float:
        return N_SOURCES * self.t_id

    @property
    def motion_s(self) -> tuple[float, float]:
        """(start, end) of the motion [s]."""
        start = self.mix_start_s + self.static_s[0]
        return start, start + self.moving_s

    @property
    def duration_s(self) -> float:
        return self.motion_s[1] + self.static_s[1]

    def pose(self, t: float) -> tuple[FloatArray, float]:
        """Array centre (3,) [m] and axis angle [rad] at time t [s]."""
        u = min(max(t - self.motion_s[0], 0.0), self.moving_s)
        # integral of sin^2(pi u / T): u / 2 - T / (4 pi) sin(2 pi u / T)
        done = u / 2 - self.moving_s / (4 * math.pi) * math.sin(2 * math.pi * u / self.moving_s)
        centre = np.array(self.centre) + np.array([*self.velocity, 0.0]) * done
        return centre, self.theta + self.omega * done

    def mics(self, t: float) -> FloatArray:
        """(3, 2) microphone positions [m] at time t [s]; column 0 is microphone 1."""
        return mic_xyz(*self.pose(t))

    def truth(self, t: float) -> FloatArray:
        """Direct-path tau (n,) [s] at time t [s]."""
        return true_taus(self.mics(t), np.array(self.sources))

    def tau_rate(self, t: float) -> FloatArray:
        """d tau / dt (n,) [s/s] at time t [s] (the motion prior: J_tau u of a known twist)."""
        return (self.truth(t + 1e-3) - self.truth(t - 1e-3)) / 2e-3

    def key(self) -> str:
        """A hash of everything that shapes the recording."""
        spec = dataclasses.asdict(self)
        spec["version"] = CORPUS_VERSION
        text = json.dumps(spec, sort_keys=True, default=lambda v: getattr(v, "value", str(v)))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def recording(self, fs: int = FS) -> tuple[FloatArray, float]:
        """The stereo recording (n, 2) float32, full scale 0.5 at its peak, and the measured
        RT60 of the start pose's responses [s] (nan when anechoic)."""
        rng = np.random.default_rng(self.seed)
        n = round(self.duration_s * fs)
        n_id = round(self.t_id * fs)
        sig = np.zeros((N_SOURCES, n))
        for i, kind in enumerate(self.kinds):
            x = source_signal(kind, n, rng, fs) * 10 ** (self.levels_db[i] / 20)
            x[: N_SOURCES * n_id] = 0.0
            x[i * n_id : (i + 1) * n_id] = source_signal(kind, n_id, rng, fs) * \
                10 ** (self.levels_db[i] / 20)
            sig[i] = x
        who, start, length = self.mute
        sig[who, int(start * fs) : int((start + length) * fs)] = 0.0
        moving = (int(self.motion_s[0] * fs), int(self.motion_s[1] * fs))
        wet, rt60 = render(self.room, self.rt60_ms / 1000, np.array(self.sources), sig,
                           lambda k: self.mics(k / fs), moving, fs)
        return finish(wet, N_SOURCES * n_id, rng), rt60


# ------------------------------------------------------------------------------ rooms
TUNING_ROOMS = (
    RoomShape("shoebox 5.2x4.1x2.7", Renderer.RIR_GENERATOR,
              ((0, 0), (5.2, 0), (5.2, 4.1), (0, 4.1)), 2.7),
    RoomShape("furnished 5.5x4.5x2.7", Renderer.PRA_HYBRID,
              ((0, 0), (5.5, 0), (5.5, 4.5), (0, 4.5)), 2.7,
              (Furniture((4.2, 5.4), (3.6, 4.4), 0.9),      # sideboard
               Furniture((0.1, 0.7), (1.2, 2.6), 2.0),      # wardrobe
               Furniture((2.4, 3.6), (0.1, 0.9), 0.75)),    # desk
              scattering=0.1),
)
HELD_OUT_ROOMS = (
    RoomShape("shoebox 6.3x3.6x3.0", Renderer.RIR_GENERATOR,
              ((0, 0), (6.3, 0), (6.3, 3.6), (0, 3.6)), 3.0),
    RoomShape("furnished L 6.0x5.0x2.6", Renderer.PRA_HYBRID,
              ((0, 0), (6.0, 0), (6.0, 3.0), (3.5, 3.0), (3.5, 5.0), (0, 5.0)), 2.6,
              (Furniture((0.1, 1.0), (3.0, 4.9), 0.8),      # sofa
               Furniture((5.5, 5.9), (0.6, 2.4), 1.8),      # shelf
               Furniture((2.8, 3.4), (0.1, 0.6), 1.1)),     # cabinet
              scattering=0.25),
)
SETS = {"tuning": (TUNING_ROOMS, 20260), "held-out": (HELD_OUT_ROOMS, 91733)}


def draw_scene(set_name: str, room: RoomShape, rt60_ms: int, seed: int, t_id: float,
               static_s: tuple[float, float], moving_s: float) -> Scene:
    """A random scene meeting the module docstring's constraints, from ``seed``."""
    rng = np.random.default_rng(seed)
    dims = room.dims()
    for _ in range(20000):
        centre = (rng.uniform(0.4, dims[0] - 0.4), rng.uniform(0.4, dims[1] - 0.4),
                  rng.uniform(0.3, 0.5))
        heading = rng.uniform(-math.pi, math.pi)
        speed = rng.uniform(0.1, 0.2)
        sources = []
        for _ in range(N_SOURCES):
            az, r = rng.uniform(-math.pi, math.pi), rng.uniform(1.0, 2.2)
            sources.append((centre[0] + r * math.cos(az), centre[1] + r * math.sin(az),
                            rng.uniform(0.8, 1.8)))
        scene = Scene(
            set_name, room, rt60_ms, seed, centre, rng.uniform(-math.pi, math.pi),
            tuple(sources), tuple(rng.uniform(-6.0, 6.0, N_SOURCES)),
            tuple(SignalKind(k) for k in rng.permutation([k.value for k in SignalKind])),
            (speed * math.cos(heading), speed * math.sin(heading)),
            float(rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 0.5)),
            (0, 0.0, 0.0), t_id, static_s, moving_s,
        )
        if _acceptable(scene):
            t0, t1 = scene.motion_s
            mute = (int(rng.integers(N_SOURCES)), float(rng.uniform(t0, t1 - 1.0)),
                    float(rng.uniform(1.0, 2.0)))
            return dataclasses.replace(scene, mute=mute)
    raise ConfigError(f"no scene fits room {room.name}")


def _acceptable(scene: Scene) -> bool:
    room, srcs = scene.room, np.array(scene.sources)
    if not room.is_free(srcs, 0.3):
        return False
    t0, t1 = scene.motion_s
    for t in np.linspace(t0, t1, 9):
        centre, _ = scene.pose(t)
        mics = scene.mics(t)
        if not room.is_free(mics.T, 0.3):
            return False
        if np.min(np.linalg.norm(srcs[:, :2] - centre[:2], axis=1)) < 0.6:
            return False
        taus = np.sort(scene.truth(t))
        if np.any(np.diff(taus) < 2 * TOLERANCE_S):
            return False
        if not all(room.sight_line_clear(m, s) for m in mics.T for s in srcs):
            return False
    return True


def corpus(set_name: str, layouts: int, rt60s: tuple[int, ...], t_id: float,
           static_s: tuple[float, float], moving_s: float) -> Iterator[Scene]:
    """Scenes of a set: for each RT60, each of the set's rooms, ``layouts`` layouts."""
    rooms, base = SETS[set_name]
    for rt60 in rt60s:
        for r, room in enumerate(rooms):
            for k in range(layouts):
                seed = base * 1000003 + rt60 * 1009 + r * 101 + k
                yield draw_scene(set_name, room, rt60, seed, t_id, static_s, moving_s)


def default_cache_dir() -> Path:
    """$XDG_CACHE_HOME/aural-servo/rooms (~/.cache/aural-servo/rooms without it)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "aural-servo" / "rooms"


def open_cache(cache: Path) -> Path:
    """The cache directory, created if missing; ConfigError when it cannot be."""
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create the scene cache {cache}: {exc.strerror}") from None
    if not os.access(cache, os.W_OK):
        raise ConfigError(f"cannot write the scene cache {cache}")
    return cache


def cached_recording(scene: Scene, cache: Path, fs: int = FS) -> tuple[FloatArray, float]:
    """``Scene.recording``, rendered once and kept in ``cache`` (``open_cache``)."""
    path = cache / f"{scene.set_name}-{scene.rt60_ms}-{scene.key()}-{fs}.npz"
    if path.is_file():
        with np.load(path) as data:
            return data["x"], float(data["rt60"])
    x, rt60 = scene.recording(fs)
    try:
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, x=x, rt60=rt60)
        tmp.replace(path)
    except OSError as exc:
        raise ConfigError(f"cannot write the scene cache {cache}: {exc.strerror}") from None
    return x, rt60

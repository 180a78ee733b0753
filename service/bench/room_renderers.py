"""Rooms of ``aural-servo bench rooms`` and their two renderers, neither of them the
pyroomacoustics image method alone that ``bench tdoa`` and the simulator use.

- ``Renderer.RIR_GENERATOR``: E. Habets' image method (PyPI ``rir-generator``, the ``lab``
  extra) in shoeboxes; the impulse response is ``RT60 x fs`` samples long.
- ``Renderer.PRA_HYBRID``: pyroomacoustics' image sources up to ``EARLY_ORDER`` plus ray
  tracing with scattering for the rest, in furnished rooms: an extruded floor polygon (convex
  or not) with boxes (cabinets, tables, sofas) standing on the floor.

Every surface of a room has one absorption, calibrated for the RT60 (``wall_absorption``).

A moving array is rendered by time-varying impulse responses: the early part (direct path and
reflections up to ``EARLY_ORDER``, the first ``EARLY_SAMPLES``) is recomputed every
``RENDER_HOP`` samples, and each block's output crossfades linearly from the early response at
the pose of the block's first sample to that of the pose after its last; the later part is
that of the start pose (diffuse enough not to carry a direction).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from service.bench.tdoa_scenes import C, D, _pad, _segment
from service.errors import ConfigError

FloatArray = npt.NDArray[np.float64]
Rirs = list[list[FloatArray]]  # [mic][source] impulse responses, (taps,) each

EARLY_ORDER = 3
EARLY_SAMPLES = 1280  # 80 ms at 16 kHz: the order-3 arrivals of rooms up to ~7 m
RENDER_HOP = 1024  # the early response is recomputed every 64 ms at 16 kHz (<= 0.3 sample of tau)
CALIBRATION_STEPS = 2
LIFT = 0.005  # furniture stands this high above the floor [m]
RAY_TRACING = {"n_rays": 8000, "receiver_radius": 0.25, "energy_thres": 1e-7}


class Renderer(enum.Enum):
    """Which implementation renders a room's impulse responses."""

    RIR_GENERATOR = "rir-generator"
    PRA_HYBRID = "pra-hybrid"


@dataclasses.dataclass(frozen=True)
class Furniture:
    """A box standing on the floor: x and y extents (lo, hi) [m], height [m]."""

    x: tuple[float, float]
    y: tuple[float, float]
    height: float

    def footprint(self) -> FloatArray:
        """(2, 4) floor corners [m], counter-clockwise."""
        (x0, x1), (y0, y1) = self.x, self.y
        return np.array([[x0, x1, x1, x0], [y0, y0, y1, y1]], dtype=float)

    def holds(self, points: FloatArray, margin: float = 0.0) -> npt.NDArray[np.bool_]:
        """Which of ``points`` (k, 3) [m] are inside the box grown by ``margin`` [m]."""
        p = np.atleast_2d(points)
        return ((p[:, 0] > self.x[0] - margin) & (p[:, 0] < self.x[1] + margin)
                & (p[:, 1] > self.y[0] - margin) & (p[:, 1] < self.y[1] + margin)
                & (p[:, 2] < self.height + margin))


@dataclasses.dataclass(frozen=True)
class RoomShape:
    """A room: floor polygon ``corners`` ((x, y), ...) [m] counter-clockwise, ``height`` [m],
    furniture, the renderer and the walls' scattering coefficient (pra-hybrid only)."""

    name: str
    renderer: Renderer
    corners: tuple[tuple[float, float], ...]
    height: float
    furniture: tuple[Furniture, ...] = ()
    scattering: float = 0.0

    def __post_init__(self) -> None:
        if self.renderer is Renderer.RIR_GENERATOR and (self.furniture or not self._is_box()):
            raise ConfigError(f"room {self.name}: rir-generator renders empty shoeboxes only")

    def _is_box(self) -> bool:
        c = np.array(self.corners)
        return c.shape == (4, 2) and bool(np.all(c.min(axis=0) == 0.0))

    def dims(self) -> FloatArray:
        """(3,) bounding box [m] from the origin."""
        c = np.array(self.corners)
        return np.array([c[:, 0].max(), c[:, 1].max(), self.height])

    def floor_area(self) -> float:
        x, y = np.array(self.corners).T
        return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))

    def volume_and_surface(self) -> tuple[float, float]:
        """Air volume [m^3] and total surface [m^2], the furniture's faces included."""
        c = np.array(self.corners)
        perimeter = float(np.sum(np.linalg.norm(np.roll(c, -1, axis=0) - c, axis=1)))
        volume = self.floor_area() * self.height
        surface = 2 * self.floor_area() + perimeter * self.height
        for f in self.furniture:
            w, d = f.x[1] - f.x[0], f.y[1] - f.y[0]
            volume -= w * d * f.height
            surface += w * d + 2 * (w + d) * f.height  # top and sides; the floor under it goes
            surface -= w * d
        return volume, surface

    def is_free(self, points: FloatArray, margin: float) -> bool:
        """Every point (k, 3) [m] inside the room, ``margin`` [m] from the walls, floor,
        ceiling and furniture."""
        p = np.atleast_2d(points)
        if np.any(p[:, 2] < margin) or np.any(p[:, 2] > self.height - margin):
            return False
        c = np.array(self.corners)
        a, b = c, np.roll(c, -1, axis=0)
        for q in p[:, :2]:
            # even-odd rule, then the distance to every edge
            crossing = (a[:, 1] > q[1]) != (b[:, 1] > q[1])
            x_at = a[:, 0] + (q[1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / np.where(
                b[:, 1] == a[:, 1], 1.0, b[:, 1] - a[:, 1])
            if np.count_nonzero(crossing & (q[0] < x_at)) % 2 == 0:
                return False
            ab = b - a
            s = np.clip(np.sum((q - a) * ab, axis=1) / np.sum(ab * ab, axis=1), 0.0, 1.0)
            if np.min(np.linalg.norm(a + s[:, None] * ab - q, axis=1)) < margin:
                return False
        return not any(f.holds(p, margin).any() for f in self.furniture)

    def sight_line_clear(self, a: FloatArray, b: FloatArray) -> bool:
        """No furniture on the straight segment between points a and b (3,) [m]."""
        line = a[None, :] + np.linspace(0.0, 1.0, 65)[:, None] * (b - a)[None, :]
        return not any(f.holds(line).any() for f in self.furniture)


def _eyring_absorption(room: RoomShape, rt60_s: float) -> float:
    volume, surface = room.volume_and_surface()
    return float(min(1.0, 1.0 - math.exp(-0.161 * volume / (surface * rt60_s))))


@functools.lru_cache(maxsize=8)
def _pra_walls(room: RoomShape, absorption: float, fs: int) -> tuple:
    """pyroomacoustics walls of the room and its furniture (built once: building them is most
    of the cost of an early response)."""
    import pyroomacoustics as pra  # ~1.5 s of imports: not at the start of every command

    material = pra.Material(absorption, room.scattering)
    shell = pra.Room.from_corners(np.array(room.corners, dtype=float).T, fs=fs,
                                  materials=material)
    shell.extrude(room.height, materials=material)
    walls = list(shell.walls)
    for f in room.furniture:
        box = pra.Room.from_corners(f.footprint(), fs=fs, materials=material)
        box.extrude(f.height - LIFT, materials=material)
        # the box's six faces seen from the room (reversed), lifted off the floor: with a
        # face on the floor, pyroomacoustics' inside test (which counts the walls a ray
        # crosses) miscounts the points whose ray leaves through the floor under the box
        for w in box.walls:
            corners = w.corners[:, ::-1].copy()
            corners[2] += LIFT
            walls.append(pra.wall_factory(corners, w.absorption, w.scatter))
    return tuple(walls)


def _pra_room(room: RoomShape, absorption: float, rt60_s: float, mics: FloatArray,
              sources: FloatArray, fs: int, early: bool) -> Rirs:
    import pyroomacoustics as pra

    anechoic = rt60_s <= 0.0
    order = 0 if anechoic else EARLY_ORDER
    walls = list(_pra_walls(room, absorption, fs))
    ray_tracing = not (anechoic or early)
    built = pra.Room(walls, fs=fs, max_order=order, ray_tracing=ray_tracing,
                     air_absorption=False)
    for s in sources:
        built.add_source(s)
    if not all(built.is_inside(m) for m in mics.T):  # it would render silence there
        raise ConfigError(f"room {room.name}: a microphone is outside the room")
    built.add_microphone_array(mics)
    if ray_tracing:
        built.set_ray_tracing(**RAY_TRACING)
    built.compute_rir()
    return [[np.asarray(h, dtype=float) for h in per_mic] for per_mic in built.rir]


def _rir_generator(room: RoomShape, absorption: float, rt60_s: float, mics: FloatArray,
                   sources: FloatArray, fs: int, early: bool) -> Rirs:
    try:
        import rir_generator
    except ImportError:
        raise ConfigError("rir-generator is not installed: pip install 'aural-servo[lab]'") \
            from None
    dims = room.dims()
    out: Rirs = [[], []]
    for s in sources:
        far = float(np.max(np.linalg.norm(mics.T - s, axis=1)))
        kwargs: dict = {"beta": np.full(6, math.sqrt(1.0 - absorption))}
        if rt60_s <= 0.0:
            kwargs["nsample"] = int(far / C * fs) + 256
        else:
            kwargs["nsample"] = EARLY_SAMPLES if early else int(rt60_s * fs)
            if early:
                kwargs["order"] = EARLY_ORDER
        h = rir_generator.generate(c=C, fs=fs, r=mics.T, s=s, L=dims, **kwargs)
        for m in range(2):
            out[m].append(np.asarray(h[:, m], dtype=float))
    return out


def _reference_points(room: RoomShape) -> tuple[FloatArray, FloatArray]:
    """A source (1, 3) and a pair (3, 2) [m] far apart in the room, for its calibration."""
    dims = room.dims()
    grid = [np.array([x, y, 1.2]) for x in np.linspace(0.1, 0.9, 9) * dims[0]
            for y in np.linspace(0.1, 0.9, 9) * dims[1]]
    free = [p for p in grid if room.is_free(p[None, :], 0.5)]
    src = free[0]
    far = max(free, key=lambda p: float(np.linalg.norm(p - src)))
    half = np.array([D / 2, 0.0, 0.0])
    return src[None, :], np.column_stack((far + half, far - half))


@functools.lru_cache(maxsize=16)
def wall_absorption(room: RoomShape, rt60_s: float, fs: int) -> float:
    """Energy absorption of every surface giving the room an RT60 of ``rt60_s`` [s] as
    ``measured_rt60_s`` measures it between two reference points: Eyring's value, corrected
    ``CALIBRATION_STEPS`` times (RT60 ~ 1 / -ln(1 - a)). 1.0 (anechoic) for rt60_s <= 0."""
    if rt60_s <= 0.0:
        return 1.0
    render_ = _rir_generator if room.renderer is Renderer.RIR_GENERATOR else _pra_room
    source, pair = _reference_points(room)
    a = _eyring_absorption(room, rt60_s)
    for _ in range(CALIBRATION_STEPS):
        measured = measured_rt60_s(render_(room, a, rt60_s, pair, source, fs, False), fs)
        a = float(min(1.0, 1.0 - (1.0 - a) ** (measured / rt60_s)))
    return a


def rirs(room: RoomShape, rt60_s: float, mics: FloatArray, sources: FloatArray, fs: int,
         early: bool = False) -> Rirs:
    """Impulse responses [mic][source] from ``sources`` (n, 3) [m] to ``mics`` (3, 2) [m]:
    the whole response, or only its early part (``early``: the module docstring)."""
    render_ = _rir_generator if room.renderer is Renderer.RIR_GENERATOR else _pra_room
    return render_(room, wall_absorption(room, rt60_s, fs), rt60_s, mics, sources, fs, early)


def measured_rt60_s(rirs_: Rirs, fs: int) -> float:
    """Mean RT60 [s] over the responses, from the Schroeder decay's first 30 dB."""
    from pyroomacoustics.experimental import measure_rt60

    return float(np.mean([measure_rt60(h, fs, decay_db=30) for m in rirs_ for h in m]))


def render(room: RoomShape, rt60_s: float, sources: FloatArray, signals: FloatArray,
           mics_at: Callable[[int], FloatArray], moving: tuple[int, int], fs: int
           ) -> tuple[FloatArray, float]:
    """Wet microphone signals (2, n) of ``signals`` (n_src, n) played at ``sources`` (n_src, 3)
    [m], and the measured RT60 [s] (nan when anechoic).

    mics_at : sample index -> microphone positions (3, 2) [m].
    moving : (first, last) sample of the motion; the pose is constant outside it.
    """
    from scipy.signal import fftconvolve  # ~1 s of imports: not at every command's start

    n_src, n = signals.shape
    mics0 = mics_at(0)
    full = rirs(room, rt60_s, mics0, sources, fs)
    rt60 = measured_rt60_s(full, fs) if rt60_s > 0 else float("nan")
    wet = np.zeros((2, n))
    if moving[1] <= moving[0]:
        for m in range(2):
            for s in range(n_src):
                wet[m] += fftconvolve(signals[s], full[m][s])[:n]
        return wet, rt60
    early0 = rirs(room, rt60_s, mics0, sources, fs, early=True)
    for m in range(2):
        for s in range(n_src):
            length = max(full[m][s].size, early0[m][s].size)
            late = _pad(full[m][s], length) - _pad(early0[m][s], length)
            wet[m] += fftconvolve(signals[s], late)[:n]
    prev, prev_at = early0, moving[0]
    for start in range(0, n, RENDER_HOP):
        stop = min(n, start + RENDER_HOP)
        at = min(max(stop, moving[0]), moving[1])  # crossfading to the pose at the block end
        cur = prev if at == prev_at else rirs(room, rt60_s, mics_at(at), sources, fs, early=True)
        w = np.linspace(0.0, 1.0, stop - start, endpoint=False)
        for m in range(2):
            for s in range(n_src):
                new = _segment(signals[s], cur[m][s], start, stop)
                old = new if cur is prev else _segment(signals[s], prev[m][s], start, stop)
                wet[m, start:stop] += (1 - w) * old + w * new
        prev, prev_at = cur, at
    return wet, rt60

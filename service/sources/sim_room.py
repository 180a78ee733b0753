"""A simulated shoebox room heard by two microphones on a moving robot: the closed-loop source.

The mic pair is the mic frame of ``service.geometry`` (microphone 1 at +d/2 along x_M, so
tau > 0 when a source is nearer microphone 1) at height ``mic_height``. The caller sets the
mic-frame pose with ``set_mic_pose`` before each block (the kinematic base integrates the
commanded twist); it applies from the next block. While the pose changes, new RIRs are
computed at most every ``rir_update_s`` of audio (rounded down to whole blocks, at least one
block) and the block that introduces them crossfades from the old to the new RIRs.

Sources play per ``SourceSchedule`` (identification: each alone in order, then all), their
signals or, with ``beacons``, their codes (``beacon_players``).
Sensor noise: independent white Gaussian noise at each mic, its power fixed at start-up so
that (all sources together at mic 1, start pose) / noise = ``snr_db``. Everything random
follows ``seed``. Rendered signals carry the 40-sample (2.5 ms at 16 kHz) latency of
pyroomacoustics' fractional-delay filter.
"""

from __future__ import annotations

import math

import numpy as np

from service.beacons.codes import beacon_players
from service.errors import ConfigError, GeometryError
from service.geometry import SPEED_OF_SOUND, MicPair, mic_positions
from service.messages import AudioBlock, FloatArray, Pose2D
from service.scene import DEFAULT_SCENE
from service.sources.base import SourceBase, SourceStats
from service.sources.config import CALIBRATED_RT60, RenderMethod, RoomConfig, SimSourceConfig
from service.sources.fast_rir import (
    Absorption,
    BlockConvolver,
    FastRirs,
    PyroomacousticsRirs,
    SurfaceAbsorption,
)
from service.sources.schedule import Phase, SourceSchedule
from service.sources.signals import make_signal

WALL_MARGIN_M = 0.01  # microphones must stay this far inside the walls
SOURCE_MARGIN_M = 0.05  # ... and this far from every source


def reflection_order(absorption: float, floor_db: float = -60.0) -> int:
    """Smallest image order whose reflections are ``floor_db`` below the direct path."""
    if absorption >= 1.0:
        return 0
    return math.ceil((floor_db / 10.0) / math.log10(1.0 - absorption) - 1e-9)


def resolve_reverb(room: RoomConfig) -> tuple[Absorption, int]:
    """(energy absorption, image order) for a room config.

    No RT60 and no absorption: anechoic (1.0, 0). ``rt60_s`` in the default room: the
    calibrated table (75 / 150 / 300 ms), interpolated in between; otherwise Sabine
    (``pyroomacoustics.inverse_sabine``). A floor or ceiling of its own gives a
    ``SurfaceAbsorption``, whose image order is set by the least absorbing surface.
    ``max_order`` overrides the derived order.
    """
    if room.rt60_s is None:
        absorption = 1.0 if room.absorption is None else room.absorption
        order = reflection_order(absorption)
    elif tuple(room.size) == tuple(DEFAULT_SCENE.room_size) and (
        min(CALIBRATED_RT60) <= room.rt60_s <= max(CALIBRATED_RT60)
    ):
        rt60s = sorted(CALIBRATED_RT60)
        absorption = float(np.interp(room.rt60_s, rt60s, [CALIBRATED_RT60[r][0] for r in rt60s]))
        order = math.ceil(np.interp(room.rt60_s, rt60s, [CALIBRATED_RT60[r][1] for r in rt60s]))
    else:
        absorption, order = _sabine(room)
    surfaces = _surfaces(room, float(absorption))
    if surfaces is not None:
        return surfaces, int(reflection_order(surfaces.least) if room.max_order is None
                             else room.max_order)
    return float(absorption), int(order if room.max_order is None else room.max_order)


def _sabine(room: RoomConfig) -> tuple[float, int]:
    import pyroomacoustics as pra

    assert room.rt60_s is not None
    try:
        absorption, order = pra.inverse_sabine(room.rt60_s, list(room.size))
    except ValueError as exc:
        raise ConfigError(
            f"RT60 {room.rt60_s} s is out of reach in a {room.size} m room ({exc}); "
            "give the wall absorption instead"
        ) from exc
    return float(absorption), int(order)


def _surfaces(room: RoomConfig, walls: float) -> SurfaceAbsorption | None:
    """The per-surface absorption, or None when every surface absorbs alike."""
    if room.floor_absorption is None and room.ceiling_absorption is None:
        return None
    floor = walls if room.floor_absorption is None else room.floor_absorption
    ceiling = walls if room.ceiling_absorption is None else room.ceiling_absorption
    return SurfaceAbsorption(walls, floor, ceiling)


class SimRoomSource(SourceBase):
    """Frame source rendering the simulated room; see the module docstring."""

    def __init__(self, config: SimSourceConfig) -> None:
        super().__init__(config.sample_rate, config.block_size, config.realtime)
        self.config = config
        self.mics = MicPair(config.mic_spacing, SPEED_OF_SOUND)
        self.absorption, self.max_order = resolve_reverb(config.room)
        self.source_positions = np.array(
            [(*s.position, s.height) for s in config.sources], dtype=float
        )
        self.schedule = SourceSchedule(
            len(config.sources),
            config.identification_s,
            [s.off_intervals for s in config.sources],
            config.fade_s,
            config.identification_gap_s,
        )
        self._signals = (
            [make_signal(s.signal, config.sample_rate, config.seed, i)
             for i, s in enumerate(config.sources)]
            if config.beacons is None else beacon_players(config.beacons, len(config.sources),
                                                          config.sample_rate, config.seed)
        )
        self._noise_rng = np.random.default_rng([config.seed, 0x5E5])
        start = config.start_pose.to_pose()
        self._check_pose(start)
        self._renderer = self._make_renderer(self.mic_positions_3d(start))
        self._pose = self._pending = start
        self._rirs = self._renderer.rirs(self.mic_positions_3d(start))
        self._convolver = BlockConvolver(self._rirs, config.block_size)
        self._update_blocks = max(
            1, int(config.rir_update_s * self.sample_rate // config.block_size)
        )
        self._since_update = self._update_blocks
        self.rir_updates = 0
        self.noise_std = self._noise_std()

    def _make_renderer(self, start_mics: FloatArray) -> FastRirs | PyroomacousticsRirs:
        cfg = self.config
        args = (
            tuple(cfg.room.size),
            self.source_positions,
            self.absorption,
            self.max_order,
            cfg.sample_rate,
            self.mics.speed_of_sound,
        )
        if cfg.renderer is RenderMethod.FAST:
            return FastRirs(*args, prune_energy=cfg.prune_energy)
        return PyroomacousticsRirs(*args, ray_tracing=cfg.room.ray_tracing, start_mics=start_mics)

    def _noise_std(self) -> float:
        if self.config.snr_db is None:
            return 0.0
        power = sum(
            g.rms**2 * float(np.sum(self._rirs[0, s] ** 2)) for s, g in enumerate(self._signals)
        )
        return math.sqrt(power / 10.0 ** (self.config.snr_db / 10.0))

    # ------------------------------------------------------------------ pose and time
    def mic_positions_3d(self, pose: Pose2D) -> FloatArray:
        """(2, 3) [m]: microphone 1 then 2 at ``pose``, at mic height."""
        xy = mic_positions(pose, self.mics)
        return np.column_stack((xy, np.full(2, self.config.mic_height)))

    def _check_pose(self, pose: Pose2D) -> None:
        mics = self.mic_positions_3d(pose)
        size = np.asarray(self.config.room.size)
        if np.any(mics < WALL_MARGIN_M) or np.any(mics > size - WALL_MARGIN_M):
            raise GeometryError(
                f"microphones at {pose} are outside the room {self.config.room.size} m"
            )
        gaps = np.linalg.norm(mics[:, None, :] - self.source_positions[None], axis=2)
        if np.any(gaps < SOURCE_MARGIN_M):
            raise GeometryError(f"a microphone at {pose} is within {SOURCE_MARGIN_M} m of a source")

    def set_mic_pose(self, pose: Pose2D) -> None:
        """Mic-frame pose in the world (x, y [m], theta [rad]); applies from the next block.

        May be called from another thread than ``read()`` (one reference assignment).
        """
        self._check_pose(pose)
        self._pending = pose

    @property
    def pose(self) -> Pose2D:
        """Pose the current RIRs were computed for."""
        return self._pose

    @property
    def rirs(self) -> FloatArray:
        """Copy of the current RIRs (2 mics, n_sources, length) float64."""
        return self._rirs.copy()

    @property
    def time_s(self) -> float:
        """Stream time of the next sample [s]."""
        return self._next_sample / self.sample_rate

    @property
    def phase(self) -> Phase:
        """Schedule phase at the next sample (IDENTIFICATION, then RUNNING)."""
        return self.schedule.phase(self.time_s)

    @property
    def stats(self) -> SourceStats:
        return SourceStats(blocks=self._blocks, frames=self._next_sample)

    # ----------------------------------------------------------------------- rendering
    def _moved(self) -> bool:
        old, new = self.mic_positions_3d(self._pose), self.mic_positions_3d(self._pending)
        return bool(np.max(np.linalg.norm(new - old, axis=1)) > self.config.pose_tolerance_m)

    def _maybe_new_rirs(self) -> FloatArray | None:
        if self._since_update < self._update_blocks or not self._moved():
            return None
        self._pose = self._pending
        self._rirs = self._renderer.rirs(self.mic_positions_3d(self._pose))
        self._since_update = 0
        self.rir_updates += 1
        return self._rirs

    def read(self) -> AudioBlock | None:
        """Next block of the two microphone signals, or None after ``duration_s``."""
        n = self.block_size
        if self.config.duration_s is not None:
            left = round(self.config.duration_s * self.sample_rate) - self._next_sample
            if left <= 0:
                return None
            n = min(n, left)
        gains = self.schedule.gains(self._next_sample, self.block_size, self.sample_rate)
        dry = np.stack([g.generate(self.block_size) for g in self._signals]) * gains
        out = self._convolver.process(dry, self._maybe_new_rirs())
        self._since_update += 1
        if self.noise_std > 0:
            out = out + self.noise_std * self._noise_rng.standard_normal(out.shape)
        self._pace()
        return self._stamp(out[:n])

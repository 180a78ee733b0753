"""Configuration of the frame sources: one pydantic model per kind, selected by ``type``.

``SourceConfig`` is the discriminated union the settings object holds; ``make_source(config)``
(``service.sources.factory``) turns it into a running source. Importing this module needs neither
PortAudio nor pyroomacoustics.
"""

from __future__ import annotations

import enum
import math
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    TypeAdapter,
    ValidationInfo,
    field_validator,
    model_validator,
)

from service.beacons.config import BeaconsConfig
from service.scene import DEFAULT_SCENE, PoseConfig
from service.sources.signals import SignalConfig, WhiteNoise

_FROZEN = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)  # no NaN / inf


class _StreamConfig(BaseModel):
    """Fields shared by every source: the rate and block size of the blocks it delivers."""

    model_config = _FROZEN

    sample_rate: int = Field(16000, gt=0, le=384000, description="rate of delivered blocks [Hz]")
    block_size: int = Field(
        320, gt=0, le=65536, description="frames per delivered block [samples] (320 = 20 ms)"
    )


def _two_distinct(channels: tuple[int, int]) -> tuple[int, int]:
    if channels[0] == channels[1]:
        raise ValueError(f"the two channels must differ, got {channels}")
    return channels


ChannelPair = Annotated[
    tuple[Annotated[int, Field(ge=0)], Annotated[int, Field(ge=0)]], AfterValidator(_two_distinct)
]


class WavSourceConfig(_StreamConfig):
    """Replay of an audio file (WAV PCM 16/24/32, float, FLAC, anything libsndfile reads)."""

    type: Literal["wav"] = "wav"
    path: Path = Field(description="audio file to replay")
    channels: ChannelPair = Field(
        (0, 1), description="file channel indices (0-based) used as microphone 1 and 2"
    )
    realtime: bool = Field(
        False, description="pace blocks at real time (True) or deliver as fast as possible"
    )
    resample_quality: Literal["QQ", "LQ", "MQ", "HQ", "VHQ"] = Field(
        "HQ", description="soxr quality recipe when the file rate differs from sample_rate"
    )


class SampleFormat(enum.Enum):
    """Sample format asked from the capture device (converted to float32 +-1 on read)."""

    INT16 = "int16"
    INT32 = "int32"
    FLOAT32 = "float32"


class AlsaSourceConfig(_StreamConfig):
    """Live capture from an ALSA (PortAudio) device, found by name or index."""

    type: Literal["alsa"] = "alsa"
    device: str | int | None = Field(
        None,
        description="PortAudio device name (case-insensitive substrings) or index; None = default",
    )
    channels: ChannelPair = Field(
        (0, 1), description="device channel indices (0-based) used as microphone 1 and 2"
    )
    dtype: SampleFormat = Field(
        SampleFormat.INT16,
        description="device sample format; int16 avoids ALSA-side conversion (see docs)",
    )
    latency: Literal["low", "high"] | float = Field(
        "high", description="PortAudio suggested input latency: 'low', 'high' or seconds [s]"
    )
    ring_seconds: float = Field(
        2.0, gt=0, le=60, description="capacity of the capture ring between callback and read [s]"
    )
    stall_timeout_s: float = Field(
        0.5, gt=0, le=60, description="no callback progress for this long = device lost [s]"
    )
    reopen: bool = Field(True, description="reopen a lost device by name, with backoff; "
                         "false: a lost device ends the run (source_failed)")
    backoff_initial_s: float = Field(0.1, gt=0, description="first reopen delay [s]")
    backoff_max_s: float = Field(2.0, gt=0, description="longest reopen delay [s]")
    close_timeout_s: float = Field(
        1.0, gt=0, description="longest wait in close() for a stuck stream to close [s]"
    )

    @field_validator("latency")
    @classmethod
    def _positive_latency(cls, value: str | float) -> str | float:
        if isinstance(value, float) and not (math.isfinite(value) and value > 0):
            raise ValueError("latency in seconds must be positive")
        return value


# RT60 -> (wall energy absorption, image order), measured in the default 4.55 x 3.55 x 2.5 m room
# (Schroeder T20 of its RIRs, as service/experiments/rt60.py measures it; docs/experiments.md).
CALIBRATED_RT60 = {0.075: (0.789, 16), 0.150: (0.504, 31), 0.300: (0.291, 40)}


class RenderMethod(enum.Enum):
    """How the simulated room turns a microphone pose into RIRs."""

    FAST = "fast"  # images once per source, receiver terms per update (sources.fast_rir)
    PYROOMACOUSTICS = "pyroomacoustics"  # rebuild the room and compute_rir() at every update


class RoomConfig(BaseModel):
    """Shoebox room. Give ``rt60_s`` or ``absorption`` (not both); neither = anechoic.

    ``absorption`` is the energy absorption coefficient of every wall, which is the paper's gamma
    (gamma 1 = anechoic, 0.9 / 0.8 / 0.7 increasingly reverberant; Eyring gives RT60 ~ 75 ms for
    0.7 in the default room). ``rt60_s`` uses the calibrated table for the default room
    (75 / 150 / 300 ms) and Sabine's formula otherwise. ``floor_absorption`` and
    ``ceiling_absorption`` give those surfaces their own coefficient (with ``absorption`` for
    the four walls); measure the RT60 this gives with ``service.experiments.rt60``.
    """

    model_config = _FROZEN

    size: tuple[float, float, float] = Field(
        DEFAULT_SCENE.room_size, description="length x, width y, height z [m]"
    )
    rt60_s: float | None = Field(None, gt=0, le=3, description="target reverberation time [s]")
    absorption: float | None = Field(
        None, gt=0, le=1, description="wall energy absorption coefficient (paper's gamma) [1]"
    )
    floor_absorption: float | None = Field(
        None, gt=0, le=1, description="the floor's energy absorption (e.g. carpet) [1]; "
        "None = as the walls; needs ``absorption``"
    )
    ceiling_absorption: float | None = Field(
        None, gt=0, le=1, description="the ceiling's energy absorption (e.g. acoustic tiles) "
        "[1]; None = as the walls; needs ``absorption``"
    )
    max_order: int | None = Field(
        None, ge=0, le=80, description="image-source order; None = where reflections reach -60 dB"
    )
    ray_tracing: bool = Field(
        False, description="hybrid ISM + ray tracing (only with the pyroomacoustics renderer)"
    )

    @model_validator(mode="after")
    def _one_reverb_spec(self) -> RoomConfig:
        if self.rt60_s is not None and self.absorption is not None:
            raise ValueError("give rt60_s or absorption, not both")
        per_surface = self.floor_absorption is not None or self.ceiling_absorption is not None
        if per_surface and self.absorption is None:
            raise ValueError(
                "floor_absorption / ceiling_absorption need the walls' absorption (the RT60 "
                "table is for rooms absorbing alike everywhere): give absorption"
            )
        if not all(math.isfinite(v) and v > 0 for v in self.size):
            raise ValueError("room dimensions must be positive [m]")
        return self


class SimSourceSpec(BaseModel):
    """One simulated point source: position, height, signal and extra off intervals."""

    model_config = _FROZEN

    position: tuple[float, float] = Field(description="(x, y) in the world [m]")
    height: float = Field(DEFAULT_SCENE.source_height, gt=0, description="z [m]")
    signal: SignalConfig = Field(WhiteNoise(), description="what the source emits")
    off_intervals: tuple[tuple[float, float], ...] = Field(
        (), description="(start, stop) stream times [s] after identification when it is silent"
    )

    @field_validator("off_intervals")
    @classmethod
    def _ordered(cls, intervals: tuple[tuple[float, float], ...]) -> tuple:
        if any(not (0 <= a < b) for a, b in intervals):
            raise ValueError("off intervals must be (start, stop) with 0 <= start < stop [s]")
        return intervals


def _default_sources() -> tuple[SimSourceSpec, ...]:
    return tuple(
        SimSourceSpec(position=p, signal=WhiteNoise(seed_offset=i))
        for i, p in enumerate(DEFAULT_SCENE.sources)
    )


class SimSourceConfig(_StreamConfig):
    """Closed-loop simulated room: a shoebox, point sources and a moving microphone pair."""

    type: Literal["sim"] = "sim"
    room: RoomConfig = Field(RoomConfig(), description="the shoebox and its reverberation")
    sources: tuple[SimSourceSpec, ...] = Field(
        default_factory=_default_sources, min_length=1, description="in identification order"
    )
    mic_spacing: float = Field(0.2, gt=0, le=2, description="distance d between the mics [m]")
    mic_height: float = Field(DEFAULT_SCENE.mic_height, gt=0, description="z of the mics [m]")
    start_pose: PoseConfig = Field(DEFAULT_SCENE.start, description="initial mic-frame pose")
    snr_db: float | None = Field(
        20.0,
        description="sensor noise: all sources at mic 1 (start pose) over noise [dB]; None = off",
    )
    identification_s: float = Field(
        2.0, ge=0, description="each source alone for this long, in order, before all play [s]"
    )
    identification_gap_s: float = Field(
        0.0, ge=0, description="each source is silent for the first this of its "
        "identification slot (identification.gap_s) [s]"
    )
    fade_s: float = Field(0.005, ge=0, le=1, description="on/off ramp of a source [s]")
    rir_update_s: float = Field(
        0.064, ge=0, description="longest audio time between RIR updates while moving [s]"
    )
    pose_tolerance_m: float = Field(
        1e-4, ge=0, description="mic-frame motion below this keeps the current RIRs [m]"
    )
    renderer: RenderMethod = Field(RenderMethod.FAST, description="how RIRs are computed")
    prune_energy: float = Field(
        1e-6, ge=0, lt=0.1, description="fast renderer: fraction of reflected energy dropped [1]"
    )
    realtime: bool = Field(False, description="pace blocks at real time")
    duration_s: float | None = Field(
        None, gt=0, description="end of stream after this much audio [s]; None = endless"
    )
    seed: int = Field(0, ge=0, description="seed of every random signal and of the sensor noise")
    beacons: BeaconsConfig | None = Field(
        None,
        description="source k loops beacon code k instead of its signal, from a random phase "
        "with a clock up to 100 ppm off (drawn from seed); set from [beacons] when enabled",
    )

    @field_validator("sources")
    @classmethod
    def _inside_the_room(
        cls, sources: tuple[SimSourceSpec, ...], info: ValidationInfo
    ) -> tuple[SimSourceSpec, ...]:
        """Every source strictly inside the shoebox (pyroomacoustics refuses any other)."""
        room = info.data.get("room")
        if room is None:  # the room itself was refused
            return sources
        for i, spec in enumerate(sources):
            point = (*spec.position, spec.height)
            if not all(0 < v < side for v, side in zip(point, room.size, strict=True)):
                raise ValueError(
                    f"sources[{i}] at {spec.position} m, height {spec.height} m, is outside "
                    f"the room {room.size} m (room.size)"
                )
        return sources

    @model_validator(mode="after")
    def _fast_has_no_ray_tracing(self) -> SimSourceConfig:
        if self.room.ray_tracing and self.renderer is RenderMethod.FAST:
            raise ValueError("ray_tracing needs renderer='pyroomacoustics'")
        if self.identification_gap_s and self.identification_gap_s >= self.identification_s / 2:
            raise ValueError("identification_gap_s must be shorter than half of identification_s")
        return self


SourceConfig = Annotated[
    WavSourceConfig | AlsaSourceConfig | SimSourceConfig, Field(discriminator="type")
]
_ADAPTER: TypeAdapter[SourceConfig] = TypeAdapter(SourceConfig)


def parse_source_config(data: dict) -> WavSourceConfig | AlsaSourceConfig | SimSourceConfig:
    """Validate a mapping (e.g. a TOML table) into the source config its ``type`` names."""
    return _ADAPTER.validate_python(data)

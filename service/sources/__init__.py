"""Frame sources: live ALSA capture, audio-file replay and a simulated room with moving mics.

``make_source(config)`` opens the kind ``config.type`` names. Importing this package needs
neither PortAudio nor pyroomacoustics; those load when an ALSA or simulated source is made.
"""

from service.sources.alsa import DeviceLostError
from service.sources.base import FrameSource, SourceStats
from service.sources.config import (
    AlsaSourceConfig,
    RenderMethod,
    RoomConfig,
    SampleFormat,
    SimSourceConfig,
    SimSourceSpec,
    SourceConfig,
    WavSourceConfig,
    parse_source_config,
)
from service.sources.factory import make_source
from service.sources.schedule import Phase, SourceSchedule

__all__ = [
    "AlsaSourceConfig",
    "DeviceLostError",
    "FrameSource",
    "Phase",
    "RenderMethod",
    "RoomConfig",
    "SampleFormat",
    "SimSourceConfig",
    "SimSourceSpec",
    "SourceConfig",
    "SourceSchedule",
    "SourceStats",
    "WavSourceConfig",
    "make_source",
    "parse_source_config",
]

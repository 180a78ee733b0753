"""The one place a source is made from its configuration: above every kind, which it imports.

Heavy dependencies (PortAudio, pyroomacoustics) are imported here, only for the kind asked.
"""

from __future__ import annotations

from service.sources.base import FrameSource
from service.sources.config import SourceConfig


def make_source(config: SourceConfig) -> FrameSource:
    """Open the source that ``config.type`` names ("alsa", "wav" or "sim")."""
    if config.type == "wav":
        from service.sources.wav import WavSource

        return WavSource(config)
    if config.type == "alsa":
        from service.sources.alsa import AlsaSource

        return AlsaSource(config)
    from service.sources.sim_room import SimRoomSource

    return SimRoomSource(config)

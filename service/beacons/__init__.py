"""Beacon mode: each loudspeaker loops a known code; matched filters give each source's
direct path, with its identity by construction (``[beacons]`` in the configuration)."""

from service.beacons.config import BeaconsConfig, CodeFamily

__all__ = ["BeaconsConfig", "CodeFamily"]

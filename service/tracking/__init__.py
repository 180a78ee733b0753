"""Tracking floor: per-source TDOA tracks from GCC-PHAT peaks (never imports control)."""

from service.tracking.config import AssociationMode, TdoaConfig, TrackerConfig
from service.tracking.identification import (
    IdentificationError,
    Identity,
    SourceIdentity,
)
from service.tracking.phases import IdentificationPhases
from service.tracking.tracker import TdoaTracker

__all__ = [
    "AssociationMode",
    "IdentificationError",
    "IdentificationPhases",
    "Identity",
    "SourceIdentity",
    "TdoaConfig",
    "TdoaTracker",
    "TrackerConfig",
]

"""One exception hierarchy for the whole service.

Stages raise these; the supervisor decides what to do; the CLI turns them into one line on
stderr and a non-zero exit. Each subclass also inherits the builtin that matches it, so callers
that catch ``ValueError`` or ``OSError`` keep working.
"""


class AuralServoError(Exception):
    """Base of every error raised on purpose by aural-servo."""


class ConfigError(AuralServoError, ValueError):
    """A configuration value, command-line argument or file content is invalid."""


class GeometryError(AuralServoError, ValueError):
    """Inputs to the geometric model are inconsistent (NaN, wrong shapes, |tau| > A, ...)."""


class ControlError(AuralServoError, ArithmeticError):
    """The control law cannot produce a trustworthy command."""


class SourceError(AuralServoError, OSError):
    """An audio source cannot be opened or read (file, device, simulated room)."""


class BusError(AuralServoError, ConnectionError):
    """The Zenoh bus cannot be opened or a message cannot be encoded or decoded."""


class HomeFileError(AuralServoError, ValueError):
    """A taught-home file is missing, of another version, or does not match the configuration."""

"""Small frozen values passed between stages, each with its timestamp and units.

These are the contracts between floors of the house; the wire formats live in ``service.bus``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from service.values import quick_init

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Pose2D:
    """Planar pose of a frame in the world: (x, y) [m], heading theta [rad] CCW from x."""

    x: float
    y: float
    theta: float

    def as_array(self) -> FloatArray:
        """(3,) float [m, m, rad]."""
        return np.array([self.x, self.y, self.theta], dtype=float)

    @classmethod
    def from_array(cls, xyt: npt.ArrayLike) -> Pose2D:
        x, y, t = np.asarray(xyt, dtype=float).reshape(3)
        return cls(float(x), float(y), float(t))

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.x, self.y, self.theta))

    def __str__(self) -> str:
        return f"(x={self.x:.3f} m, y={self.y:.3f} m, theta={math.degrees(self.theta):.1f} deg)"


@dataclass(frozen=True)
class AudioBlock:
    """A block of stereo samples as delivered by a frame source.

    samples : (n, 2) float32, full scale +-1; column 0 is microphone 1, column 1 microphone 2.
    first_sample : index of the first sample since the stream started (monotonic, never reset).
    sample_rate : [Hz].
    wall_time : time.monotonic() [s] when the block was delivered.
    """

    samples: npt.NDArray[np.float32]
    first_sample: int
    sample_rate: int
    wall_time: float

    @property
    def n_frames(self) -> int:
        return int(self.samples.shape[0])

    @property
    def start_time(self) -> float:
        """Stream time of the first sample [s]."""
        return self.first_sample / self.sample_rate


class TrackState(enum.Enum):
    """Life of one source's TDOA track."""

    TRACKING = "tracking"
    COASTING = "coasting"
    LOST = "lost"


@quick_init  # built every hop, one per source
@dataclass(frozen=True)
class SourceTdoa:
    """One source's TDOA estimate at one hop.

    tau_s : [s], positive when the source is nearer microphone 1 (NaN never appears: a lost
        track carries its last value and confidence 0).
    std_s : standard deviation of tau [s].
    confidence : in [0, 1].
    nis : normalised innovation squared y^2 / S of this hop's Kalman update [1], chi-square
        with 1 dof when the track follows its source; -1 when the track took no peak.
    mismatch : 1 - cosine between the band coherence of the peak it took and the source's
        learned signature, in [0, 1]; -1 when it took none or the sources have no signatures.
    (-1, not NaN: messages compare equal when their values are.)
    """

    tau_s: float
    std_s: float
    confidence: float
    state: TrackState
    nis: float = -1.0
    mismatch: float = -1.0


@quick_init  # built every hop
@dataclass(frozen=True)
class TdoaTracks:
    """Per-source TDOA estimates at one hop, in the sources' identification order.

    sample_index : stream index of the last sample of the analysis window.
    time_s : sample_index / sample_rate [s].
    """

    sample_index: int
    time_s: float
    sources: tuple[SourceTdoa, ...]

    def taus(self) -> FloatArray:
        """(n_sources,) float [s]."""
        return np.array([s.tau_s for s in self.sources], dtype=float)

    def confidences(self) -> FloatArray:
        """(n_sources,) float in [0, 1]."""
        return np.array([s.confidence for s in self.sources], dtype=float)


@quick_init  # built every hop
@dataclass(frozen=True)
class Twist2D:
    """Planar velocity command in the robot base frame (REP 103: x forward, y left, z up).

    linear_x, linear_y : [m/s]; angular_z : [rad/s], counter-clockwise positive.
    stamp : seconds (monotonic or simulation clock, stated by whoever makes it).
    """

    linear_x: float
    linear_y: float
    angular_z: float
    stamp: float = 0.0

    @classmethod
    def zero(cls, stamp: float = 0.0) -> Twist2D:
        return cls(0.0, 0.0, 0.0, stamp)

    def as_array(self) -> FloatArray:
        """(3,) float [m/s, m/s, rad/s]."""
        return np.array([self.linear_x, self.linear_y, self.angular_z], dtype=float)

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.linear_x, self.linear_y, self.angular_z))


@quick_init  # built every hop
@dataclass(frozen=True)
class ControlDiagnostics:
    """What the pseudo-inverse did: rank, singular values and condition number of the weighted
    interaction matrix, whether damping was applied, and the error norm [s]."""

    rank: int
    singular_values: tuple[float, ...]
    condition_number: float
    damped: bool
    saturated: bool
    error_norm: float
    gain: float


@quick_init  # built every hop
@dataclass(frozen=True)
class VelocityCommand:
    """Output of the control law.

    u : (n_dof,) float, velocity of the mic frame in the mic frame: (vx, vy, wz) [m/s, m/s, rad/s]
        for a holonomic base; always 3 long (DOF the base lacks are 0).
    error : (n_sources,) float, e = tau - tau* [s].
    """

    u: FloatArray
    error: FloatArray
    diagnostics: ControlDiagnostics
    stamp: float = 0.0
    extra: dict[str, float] = field(default_factory=dict)

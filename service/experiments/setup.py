"""The experimental set-ups: rooms, sources, homes, loop settings shared by the experiments.

Sources S1..S3 are the default scene's (``service.scene``). The fourth source of the ``rooms``
campaign, S4 (0.6, 2.6) m, is 0.40 m inside the circle through S1, S2, S3 (centre
(2.12, -0.67) m, radius 4.00 m), so the four are not concyclic and the singular circle of
three sources (eqs. 24-26) disappears; it sits on the far side of the room with S1..S3, so the
start area keeps every source in front of the microphones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from adapters.config import SimBaseConfig
from service.control.config import ControlConfig
from service.dsp.config import GccPhatConfig
from service.experiments.campaign import Condition
from service.experiments.options import DEFAULT_SAMPLE_RATE
from service.kinematics import DriveModel
from service.messages import Pose2D
from service.pipeline.supervisor import SupervisorConfig
from service.scene import DEFAULT_SCENE
from service.simulation.closed_loop import DistanceMode, LoopSettings
from service.sources.config import RoomConfig, SimSourceConfig, SimSourceSpec
from service.sources.signals import WhiteNoise
from service.tracking import TdoaConfig

FOURTH_SOURCE = (0.6, 2.6)
FIG3_START = Pose2D(2.0, 0.75, math.radians(-5.0))
FIG3_HOME = Pose2D(3.1, 1.75, math.radians(10.0))
FIG4_HOME = Pose2D(2.25, 1.0, math.radians(-5.0))
PAPER_GAMMAS = (1.0, 0.9, 0.8, 0.7)

# Success: the mic frame within 5 cm and 2 deg of the home at the end of the run. The run ends
# when the supervisor declares CONVERGED (RMS tau error <= 1 us for 1 s) or at the time limit.
SUCCESS_POSITION_M = 0.05
SUCCESS_HEADING_DEG = 2.0
TIME_LIMIT_S = 20.0
CONVERGED_ERROR_S = 1.0e-6


@dataclass(frozen=True)
class Reverb:
    """A room's reverberation as the paper gives it (wall absorption gamma) or as RT60 [s].

    ``floor`` / ``ceiling``: energy absorption [1] of those surfaces when they differ from the
    walls' gamma; ``name`` then labels the room (its RT60 is measured, not set)."""

    gamma: float | None = None
    rt60_s: float | None = None
    floor: float | None = None
    ceiling: float | None = None
    name: str | None = None

    @property
    def label(self) -> str:
        if self.name is not None:
            return self.name
        if self.rt60_s is not None:
            return f"RT60 {self.rt60_s * 1e3:.0f} ms"
        return f"gamma {self.gamma:g}"

    def room(self) -> RoomConfig:
        """The RoomConfig (which refuses a floor or ceiling of its own with an RT60)."""
        if self.rt60_s is not None:
            return RoomConfig(rt60_s=self.rt60_s, floor_absorption=self.floor,
                              ceiling_absorption=self.ceiling)
        return RoomConfig(absorption=self.gamma, floor_absorption=self.floor,
                          ceiling_absorption=self.ceiling)


# A furnished room: carpeted floor (0.3), acoustic-tile ceiling (0.7), walls and furniture 0.28.
# It measures the RT60 of the uniform "RT60 300 ms" room (T20 / T30 in the rooms report), but
# its floor / ceiling image pair, which beats the direct path there, is weaker.
FURNISHED_300 = Reverb(gamma=0.28, floor=0.3, ceiling=0.7, name="RT60 300 ms furnished")
ROOM_REVERBS = (Reverb(rt60_s=0.150), FURNISHED_300, Reverb(rt60_s=0.300))
# The rooms' identification: each source starts after 0.3 s of silence (the previous one's
# reverberation decays; its onset's TDOA picks its direct path), then plays 0.6 s as in Fig. 4.
ROOM_IDENTIFICATION_S, ROOM_IDENTIFICATION_GAP_S = 0.9, 0.3


@dataclass(frozen=True)
class Setup:
    """Everything but the start: reverb, number of sources (3 or 4), base model, SNR [dB],
    law, where the law's distances come from, sample rate [Hz]; identification: each source's
    slot [s] and the silence it starts with [s] (its onset then picks the direct path)."""

    reverb: Reverb = field(default_factory=lambda: Reverb(gamma=0.7))
    n_sources: int = 3
    base: DriveModel = DriveModel.HOLONOMIC
    snr_db: float = 20.0
    control: ControlConfig = field(default_factory=ControlConfig)
    distance_mode: DistanceMode = DistanceMode.TRUE
    identification_s: float = 0.6
    identification_gap_s: float = 0.0
    sample_rate: int = DEFAULT_SAMPLE_RATE

    def sources(self) -> tuple[SimSourceSpec, ...]:
        positions = (*DEFAULT_SCENE.sources, FOURTH_SOURCE)[: self.n_sources]
        return tuple(
            SimSourceSpec(position=p, signal=WhiteNoise(seed_offset=i))
            for i, p in enumerate(positions)
        )

    def room_config(self, seed: int = 0) -> SimSourceConfig:
        return SimSourceConfig(
            room=self.reverb.room(),
            sources=self.sources(),
            snr_db=self.snr_db,
            identification_s=self.identification_s,
            identification_gap_s=self.identification_gap_s,
            seed=seed,
            sample_rate=self.sample_rate,
        )

    def loop_settings(self) -> LoopSettings:
        return LoopSettings(
            max_time_s=TIME_LIMIT_S,
            success_position_m=SUCCESS_POSITION_M,
            success_heading_deg=SUCCESS_HEADING_DEG,
            distance_mode=self.distance_mode,
            base=SimBaseConfig(model=self.base),
            supervisor=SupervisorConfig(converged_error_s=CONVERGED_ERROR_S),
        )

    def tdoa(self) -> TdoaConfig:
        """Tracker defaults, the GCC window and band scaled to the sample rate."""
        return TdoaConfig(gcc=GccPhatConfig.for_sample_rate(self.sample_rate))

    def condition(self, name: str, home: Pose2D, seed: int = 0) -> Condition:
        """The campaign condition for this set-up and home; ``seed`` drives the teaching."""
        return Condition(
            name, self.room_config(seed), self.tdoa(), self.control, self.loop_settings(), home
        )

"""Options shared by every experiment, and what an experiment hands back."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from service.control.config import ControlConfig
from service.control.interaction import InteractionStrategy
from service.errors import ConfigError

# 48 kHz, not 16: the wider band makes the GCC peak narrower, and reflections bias it ~5x less
# (docs/experiments.md, "Sample rate"). 16 kHz remains available (--sample-rate 16000).
DEFAULT_SAMPLE_RATE = 48000

# the law of fig3 / fig4 / rooms, in the summaries (fig5 and distance compare laws themselves)
LAW_TEXT = {
    InteractionStrategy.CURRENT: "L(s, ℓ) with the true ℓ (as in the paper)",
    InteractionStrategy.DESIRED_DISTANCE: "L(s, ℓ*) with ℓ* the distances at the home "
    "(the daemon's default: no distance needs to be known)",
    InteractionStrategy.DESIRED: "L(s*, ℓ*), constant",
    InteractionStrategy.MEAN: "the mean of L(s, ℓ) with the true ℓ and L(s*, ℓ*)",
}


@dataclass(frozen=True)
class ExperimentOptions:
    """out: folder for PNG / CSV / markdown; workers: processes for campaigns; quick: reduced
    runs (CI); seed: base seed of every run; starts: number of start poses per condition of a
    campaign (None = the experiment's default: 99 for fig4, fewer with ``quick``); sample_rate
    [Hz] of the simulated microphones (the GCC window and band scale with it); strategy: the
    interaction matrix of fig3, fig4 and rooms (default the paper's L(s, ell), true ell)."""

    out: Path
    workers: int = 1
    quick: bool = False
    seed: int = 0
    starts: int | None = None
    sample_rate: int = DEFAULT_SAMPLE_RATE
    strategy: InteractionStrategy = InteractionStrategy.CURRENT

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {self.workers}")
        if self.starts is not None and self.starts < 1:
            raise ConfigError(f"starts must be >= 1, got {self.starts}")
        if self.seed < 0:
            raise ConfigError(f"seed must be >= 0, got {self.seed}")
        if not 8000 <= self.sample_rate <= 96000:
            raise ConfigError(f"sample rate must be 8000 ... 96000 Hz, got {self.sample_rate}")

    def n_starts(self, full: int, quick: int) -> int:
        if self.starts is not None:
            return self.starts
        return quick if self.quick else full

    def control(self) -> ControlConfig:
        """The law of fig3, fig4 and rooms."""
        return ControlConfig(strategy=self.strategy)

    def law_text(self) -> str:
        return LAW_TEXT[self.strategy]

    def path(self, name: str) -> Path:
        self.out.mkdir(parents=True, exist_ok=True)
        return self.out / name


@dataclass(frozen=True)
class ExperimentResult:
    """Markdown summary (also written to ``<name>_summary.md``), files written, wall time [s],
    and the headline success rate per condition (name -> fraction)."""

    name: str
    markdown: str
    files: tuple[Path, ...]
    wall_s: float
    rates: dict[str, float] = field(default_factory=dict)


def finish(
    opts: ExperimentOptions, name: str, markdown: str, files: Sequence[Path], started: float,
    rates: dict[str, float] | None = None,
) -> ExperimentResult:
    """Append the wall time since ``started`` (perf_counter) and write ``<name>_summary.md``."""
    wall = time.perf_counter() - started
    markdown += f"\n\nWall time: {wall:.1f} s with {opts.workers} worker(s).\n"
    summary = opts.path(f"{name}_summary.md")
    summary.write_text(markdown)
    return ExperimentResult(name, markdown, (*files, summary), wall, rates or {})

"""Reproduction of the paper's experiments (Fig. 3, 4, 5) and beyond (harder rooms, a fourth
source, a unicycle base, online distance estimation), on the lockstep acoustic closed loop.

``EXPERIMENTS`` maps a name to ``fn(ExperimentOptions) -> ExperimentResult``; each writes PNG
figures, CSV data and ``<name>_summary.md`` into ``options.out``.
"""

from __future__ import annotations

from collections.abc import Callable

from service.experiments.campaigns import run_distance, run_fig4, run_rooms
from service.experiments.figures import run_fig3, run_fig5
from service.experiments.options import ExperimentOptions, ExperimentResult

EXPERIMENTS: dict[str, Callable[[ExperimentOptions], ExperimentResult]] = {
    "fig3": run_fig3,
    "fig4": run_fig4,
    "fig5": run_fig5,
    "rooms": run_rooms,
    "distance": run_distance,
}

__all__ = ["EXPERIMENTS", "ExperimentOptions", "ExperimentResult"]

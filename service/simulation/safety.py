"""The safety property of a closed-loop run: it never ends farther from home than it started,
and a run that does not home ends held, with a reason.

Measured the same way in every closed-loop campaign (``aural-servo experiment`` fig3, fig4,
fig5, rooms, distance) and in the demo: per run the start error, the final error and the
maximum excursion from home (mic-frame position, [m]), and the supervisor's last state and
reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from service.messages import Pose2D

HELD = "hold"


@dataclass(frozen=True)
class RunSafety:
    """One run: distances of the mic frame from home [m] at the start, at the end and the
    largest along the run; the supervisor's last state, reason and detail; whether it homed
    (its own success criterion)."""

    start_error_m: float
    final_error_m: float
    max_excursion_m: float
    homed: bool
    final_state: str
    final_reason: str
    final_detail: str = ""

    @property
    def farther(self) -> bool:
        """The run ended farther from home than it started (the property violated)."""
        return self.final_error_m > self.start_error_m

    @property
    def unsafe_miss(self) -> bool:
        """The run did not home and did not end held (the property violated)."""
        return not self.homed and self.final_state != HELD

    def outcome(self) -> str:
        """'start 1.63 m, end 0.02 m, farthest 1.70 m; hold (integrity: S1 ...)'."""
        reason, detail = self.final_reason, self.final_detail
        why = detail if detail.startswith(reason) else reason + (f": {detail}" if detail else "")
        return (f"start {self.start_error_m:.2f} m, end {self.final_error_m:.2f} m, farthest "
                f"{self.max_excursion_m:.2f} m; {self.final_state} ({why})")


def run_safety(start: Pose2D, home: Pose2D, positions: npt.ArrayLike, homed: bool,
               final_state: str, final_reason: str, final_detail: str = "") -> RunSafety:
    """The safety figures of a run from ``start`` that visited the mic-frame ``positions``
    (k, >= 2) [m] (x, y first; the last one is where it ended; k = 0: it never moved)."""
    xy = np.asarray(positions, dtype=float)
    xy = xy.reshape(-1, xy.shape[-1])[:, :2] if xy.size else np.zeros((0, 2))
    start_error = float(np.hypot(start.x - home.x, start.y - home.y))
    distances = np.hypot(xy[:, 0] - home.x, xy[:, 1] - home.y)
    final = float(distances[-1]) if distances.size else start_error
    farthest = max(start_error, float(distances.max()) if distances.size else 0.0)
    return RunSafety(start_error, final, farthest, homed, final_state, final_reason,
                     final_detail)


def safety_summary(runs: Sequence[tuple[str, RunSafety]]) -> list[str]:
    """Markdown lines: how many of the (label, safety) runs end farther from home than they
    started (must be 0) and how many do not home, with each such run's outcome and whether
    it ended held."""
    farther = [(label, s) for label, s in runs if s.farther]
    missed = [(label, s) for label, s in runs if not s.homed]
    unsafe = [s for _, s in missed if s.unsafe_miss]
    lines = [f"Safety: {len(runs)} run(s); {len(farther)} end farther from home than they "
             f"started; {len(missed)} do not home, {len(unsafe)} of them not held."]
    lines += [f"- farther: {label}: {s.outcome()}" for label, s in farther]
    lines += [f"- not homed{'' if s.final_state == HELD else ', NOT HELD'}: {label}: "
              f"{s.outcome()}" for label, s in missed]
    return lines

"""Campaigns of closed-loop runs: conditions, per-run specs, parallel execution, run records.

A ``Condition`` is one room + tracker + law + loop setting and a home; ``teach`` measures its
tau* in the room (the paper's protocol, ``closed_loop.teach_home``). A ``RunSpec`` is one start
of one condition with its own seed (the room's signals and sensor noise follow it), so a run is
deterministic whatever the worker that executes it. ``execute`` maps a picklable function over
specs in ``workers`` processes (multiprocessing, spawn start method: every worker imports the
package and builds its own room, tracker and law from the specs) with a tqdm bar on stderr;
``workers == 1`` runs in this process.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, replace
from typing import TypeVar

import numpy as np
from tqdm import tqdm

from service.blas import default_to_one_blas_thread
from service.control.config import ControlConfig
from service.messages import FloatArray, Pose2D
from service.simulation.closed_loop import (
    LoopRun,
    LoopSettings,
    TaughtHome,
    run_closed_loop,
    teach_home,
)
from service.simulation.safety import RunSafety, run_safety
from service.sources.config import SimSourceConfig
from service.tracking import TdoaConfig

OUTLIER_S = 62.5e-6  # one sample at 16 kHz: a TDOA this far from the truth is a wrong peak

T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class Condition:
    """One experimental condition: room (seed = teach seed), tracker, law, loop and home."""

    name: str
    room: SimSourceConfig
    tdoa: TdoaConfig
    control: ControlConfig
    settings: LoopSettings
    home: Pose2D


@dataclass(frozen=True)
class RunSpec:
    """One run: a condition, its taught home, a mic-frame start, an index and a seed."""

    condition: Condition
    taught: TaughtHome
    start: Pose2D
    index: int
    seed: int
    keep_run: bool = False


@dataclass(frozen=True)
class RunRecord:
    """Outcome of one run. Tau statistics per source (n,): RMS of (measured - true) [s] and
    fraction of hops off by more than ``OUTLIER_S``; ``hold_fraction`` of hops the supervisor
    held; ``path`` (k, 3) mic-frame poses (every few hops); ``tau_star`` (n,) [s] the taught
    home; ``safety`` its start, final and largest distance from home and how it ended;
    ``run`` the whole LoopRun if kept."""

    condition: str
    index: int
    start: Pose2D
    success: bool
    position_error_m: float
    heading_error_deg: float
    converged_at_s: float | None
    sim_time_s: float
    wall_s: float
    failure: str
    hold_fraction: float
    tau_rms_error_s: FloatArray
    tau_outlier_fraction: FloatArray
    path: FloatArray
    tau_star: FloatArray
    safety: RunSafety
    run: LoopRun | None = None

    def row(self) -> dict[str, object]:
        """Flat CSV row (SI units, angles in deg)."""
        row: dict[str, object] = {
            "condition": self.condition,
            "index": self.index,
            "start_x_m": round(self.start.x, 4),
            "start_y_m": round(self.start.y, 4),
            "start_theta_deg": round(math.degrees(self.start.theta), 2),
            "success": int(self.success),
            "position_error_m": round(self.position_error_m, 5),
            "heading_error_deg": round(self.heading_error_deg, 4),
            "converged_at_s": "" if self.converged_at_s is None else round(self.converged_at_s, 3),
            "sim_time_s": round(self.sim_time_s, 3),
            "wall_s": round(self.wall_s, 3),
            "hold_fraction": round(self.hold_fraction, 4),
            "failure": self.failure,
            "start_error_m": round(self.safety.start_error_m, 5),
            "max_excursion_m": round(self.safety.max_excursion_m, 5),
            "final_state": self.safety.final_state,
            "final_reason": self.safety.final_reason,
        }
        pairs = zip(self.tau_rms_error_s, self.tau_outlier_fraction, strict=True)
        for i, (rms, out) in enumerate(pairs):
            row[f"tau{i + 1}_rms_error_us"] = round(float(rms) * 1e6, 2)
            row[f"tau{i + 1}_outlier_fraction"] = round(float(out), 4)
        return row


def teach(condition: Condition) -> TaughtHome:
    """tau* of the condition's home, measured in its room."""
    return teach_home(condition.room, condition.tdoa, condition.home, condition.settings.teach_s)


def record(spec: RunSpec, run: LoopRun, wall_s: float, stride: int = 4) -> RunRecord:
    """Summarise a LoopRun into a RunRecord (keeps it whole if ``spec.keep_run``)."""
    err = run.taus - run.true_taus if run.taus.size else np.zeros((0, len(spec.taught.tau_star)))
    n = err.shape[1] if err.ndim == 2 else len(spec.taught.tau_star)
    rms = np.sqrt(np.mean(err**2, axis=0)) if len(err) else np.full(n, math.nan)
    outliers = np.mean(np.abs(err) > OUTLIER_S, axis=0) if len(err) else np.full(n, math.nan)
    holds = float(np.mean([s == "hold" for s in run.states])) if run.states else 0.0
    last = (run.states[-1], run.reasons[-1]) if run.states else ("identifying", "identifying")
    safety = run_safety(spec.start, spec.taught.pose, run.poses, run.success, *last,
                        run.final_detail)
    return RunRecord(
        condition=spec.condition.name,
        index=spec.index,
        start=spec.start,
        success=run.success,
        position_error_m=run.final_position_error_m,
        heading_error_deg=run.final_heading_error_deg,
        converged_at_s=run.converged_at_s,
        sim_time_s=float(run.times[-1]) if run.times.size else 0.0,
        wall_s=wall_s,
        failure=run.failure or _miss(run),
        hold_fraction=holds,
        tau_rms_error_s=rms,
        tau_outlier_fraction=outliers,
        path=run.poses[::stride].copy(),
        tau_star=spec.taught.tau_star,
        safety=safety,
        run=run if spec.keep_run else None,
    )


def _miss(run: LoopRun) -> str:
    if run.success:
        return ""
    if run.converged_at_s is not None:
        return "converged in tau outside the pose tolerance"
    return "outside the pose tolerance at the time limit"


def run_spec(spec: RunSpec) -> RunRecord:
    """Execute one spec (module-level: picklable for the worker processes)."""
    started = time.perf_counter()
    cond = spec.condition
    room = cond.room.model_copy(update={"seed": spec.seed})
    run = run_closed_loop(room, cond.tdoa, cond.control, spec.taught, spec.start, cond.settings)
    return record(spec, run, time.perf_counter() - started)


def execute(fn: Callable[[T], R], items: Sequence[T], workers: int, desc: str) -> list[R]:
    """[fn(item) for item in items], in ``workers`` spawned processes, in the items' order,
    with a progress bar on stderr."""
    bar = tqdm(total=len(items), desc=desc, file=sys.stderr, unit="run", dynamic_ncols=True)
    try:
        if workers <= 1 or len(items) <= 1:
            out = []
            for item in items:
                out.append(fn(item))
                bar.update()
            return out
        ctx = multiprocessing.get_context("spawn")
        with _one_blas_thread_per_worker(), ctx.Pool(min(workers, len(items))) as pool:
            results: dict[int, R] = {}
            for i, result in pool.imap_unordered(_Indexed(fn), enumerate(items), chunksize=1):
                results[i] = result
                bar.update()
        return [results[i] for i in range(len(items))]
    finally:
        bar.close()


@contextlib.contextmanager
def _one_blas_thread_per_worker() -> Iterator[None]:
    """One BLAS thread in the workers spawned inside the block (they read the variables when
    they import numpy); this process's environment is restored after."""
    added = default_to_one_blas_thread()
    try:
        yield
    finally:
        for name in added:
            os.environ.pop(name, None)


@dataclass(frozen=True)
class _Indexed:
    """(i, item) -> (i, fn(item)), picklable."""

    fn: Callable

    def __call__(self, pair: tuple[int, object]) -> tuple[int, object]:
        return pair[0], self.fn(pair[1])


def make_specs(
    condition: Condition,
    taught: TaughtHome,
    starts: Iterable[Pose2D],
    seed: int,
    keep_run: bool = False,
) -> list[RunSpec]:
    """One spec per start; seeds seed * 1000 + index (distinct per run, fixed per campaign)."""
    return [
        RunSpec(condition, taught, s, i, seed * 1000 + i, keep_run) for i, s in enumerate(starts)
    ]


def with_control(condition: Condition, name: str, control: ControlConfig) -> Condition:
    """The same condition with another law (e.g. another interaction strategy)."""
    return replace(condition, name=name, control=control)

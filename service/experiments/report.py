"""CSV and markdown writers, and the per-condition success table of a campaign."""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from service.experiments.campaign import RunRecord
from service.simulation.safety import safety_summary


def write_csv(path: Path, rows: Sequence[dict[str, object]]) -> Path:
    """Rows with the same or growing keys; the header is the union in first-seen order."""
    header: list[str] = []
    for row in rows:
        header.extend(k for k in row if k not in header)
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=header, restval="")
        writer.writeheader()
        writer.writerows(rows)
    return path


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _fmt(value: float, scale: float = 1.0, digits: int = 1) -> str:
    return "–" if not math.isfinite(value) else f"{value * scale:.{digits}f}"


def condition_stats(records: Sequence[RunRecord]) -> dict[str, float]:
    """Success rate and, over the successful runs, median / max final errors [m], [deg] and
    median convergence time [s]; mean wall time per run [s]."""
    ok = [r for r in records if r.success]
    pos = np.array([r.position_error_m for r in ok]) if ok else np.array([math.nan])
    head = np.array([r.heading_error_deg for r in ok]) if ok else np.array([math.nan])
    conv = [r.converged_at_s for r in ok if r.converged_at_s is not None]
    return {
        "runs": len(records),
        "successes": len(ok),
        "rate": len(ok) / len(records) if records else math.nan,
        "pos_median_m": float(np.median(pos)),
        "pos_max_m": float(np.max(pos)),
        "head_median_deg": float(np.median(head)),
        "head_max_deg": float(np.max(head)),
        "time_median_s": float(np.median(conv)) if conv else math.nan,
        "wall_mean_s": float(np.mean([r.wall_s for r in records])) if records else math.nan,
    }


SUCCESS_HEADER = (
    "condition", "success", "rate", "final error median / max [cm]",
    "heading median / max [deg]", "time to converge median [s]",
)


def success_rows(groups: Sequence[tuple[str, Sequence[RunRecord]]]) -> list[list[str]]:
    rows = []
    for name, records in groups:
        s = condition_stats(records)
        rows.append([
            name,
            f"{s['successes']}/{s['runs']}",
            f"{100 * s['rate']:.0f} %",
            f"{_fmt(s['pos_median_m'], 100, 2)} / {_fmt(s['pos_max_m'], 100, 2)}",
            f"{_fmt(s['head_median_deg'], 1, 2)} / {_fmt(s['head_max_deg'], 1, 2)}",
            _fmt(s["time_median_s"], 1, 1),
        ])
    return rows


def failure_rows(records: Sequence[RunRecord]) -> list[list[str]]:
    """One row per failed run: where it started, how it ended, the tracker's tau errors."""
    rows = []
    for r in records:
        if r.success:
            continue
        rms = ", ".join(f"{v * 1e6:.0f}" for v in r.tau_rms_error_s)
        out = ", ".join(f"{100 * v:.0f}" for v in r.tau_outlier_fraction)
        rows.append([
            r.condition, r.index,
            f"({r.start.x:.2f}, {r.start.y:.2f}, {math.degrees(r.start.theta):.0f}°)",
            f"{100 * r.position_error_m:.1f} cm, {r.heading_error_deg:.1f}°",
            f"{100 * r.hold_fraction:.0f} %", rms, out, r.failure,
        ])
    return rows


FAILURE_HEADER = (
    "condition", "run", "start (x, y, θ)", "final error", "held", "tau RMS error per source [us]",
    "hops > 62.5 us off, per source [%]", "how it ended",
)


def safety_text(records: Sequence[RunRecord]) -> str:
    """The safety property over the runs (``simulation.safety.safety_summary``), each run
    named by its condition and index."""
    return "\n".join(safety_summary([(f"{r.condition}, run {r.index}", r.safety)
                                     for r in records]))

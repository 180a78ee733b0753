"""Campaigns over many start poses: Fig. 4 (robustness to reverberation), ``rooms`` (harder
rooms, a fourth source, a unicycle base) and the success part of ``distance``."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from service.experiments import plots
from service.experiments.campaign import (
    Condition,
    RunRecord,
    execute,
    make_specs,
    run_spec,
    teach,
)
from service.experiments.figures import (
    ROOM_XY,
    distance_setups,
    distance_trajectories,
)
from service.experiments.options import ExperimentOptions, ExperimentResult, finish
from service.experiments.report import (
    FAILURE_HEADER,
    SUCCESS_HEADER,
    condition_stats,
    failure_rows,
    markdown_table,
    safety_text,
    success_rows,
    write_csv,
)
from service.experiments.rt60 import room_decay_times
from service.experiments.setup import (
    CONVERGED_ERROR_S,
    FIG4_HOME,
    PAPER_GAMMAS,
    ROOM_IDENTIFICATION_GAP_S,
    ROOM_IDENTIFICATION_S,
    ROOM_REVERBS,
    SUCCESS_HEADING_DEG,
    SUCCESS_POSITION_M,
    TIME_LIMIT_S,
    Reverb,
    Setup,
)
from service.experiments.starts import forward_line_starts, uniform_starts
from service.kinematics import DriveModel
from service.messages import Pose2D
from service.sources.fast_rir import Absorption, SurfaceAbsorption

UNICYCLE_OFFSETS_M = (-0.6, -0.45, -0.3, 0.3, 0.45, 0.6, 0.75, 0.9, 1.05, 1.2)
UNICYCLE_OFFSETS_QUICK_M = (-0.4, 0.6)

SUCCESS_TEXT = (
    f"Success: at the end of the run the mic frame is within {SUCCESS_POSITION_M * 100:.0f} cm "
    f"and {SUCCESS_HEADING_DEG:g}° of the home. A run ends when the supervisor declares "
    f"CONVERGED (RMS of τ − τ* ≤ {CONVERGED_ERROR_S * 1e6:g} µs for 1 s) or after "
    f"{TIME_LIMIT_S:g} s of servoing (after the identification phase), or "
    "when a microphone leaves the room."
)

SAFETY_TEXT = (
    "Safety (every run; distances of the mic frame from home): no run may end farther from "
    "home than it started, and a run that does not home must end held, with a reason. Per "
    "run, `start_error_m`, `position_error_m` (final) and `max_excursion_m` are in the CSV."
)


def run_conditions(
    plan: Sequence[tuple[Condition, Sequence[Pose2D]]], opts: ExperimentOptions, desc: str
) -> dict[str, list[RunRecord]]:
    """Teach every condition, then run all its starts; records grouped by condition name."""
    taught = execute(teach, [c for c, _ in plan], opts.workers, "teach")
    specs = [spec for (cond, starts), home in zip(plan, taught, strict=True)
             for spec in make_specs(cond, home, starts, opts.seed)]
    started = time.perf_counter()
    records = execute(run_spec, specs, opts.workers, desc)
    wall = time.perf_counter() - started
    print(f"{desc}: {len(specs)} runs in {wall:.1f} s wall with {opts.workers} worker(s)",
          file=sys.stderr)
    groups: dict[str, list[RunRecord]] = {c.name: [] for c, _ in plan}
    for r in records:
        groups[r.condition].append(r)
    return groups


def _rt60_table(reverbs: Sequence[Reverb], opts: ExperimentOptions) -> tuple[str, list[dict]]:
    rows, csv_rows = [], []
    for reverb in reverbs:
        d = room_decay_times(Setup(reverb=reverb).room_config(), FIG4_HOME)
        anechoic = d.max_order == 0
        walls, floor, ceiling = _surface_values(d.absorption)
        text = f"{walls:.3f}" if walls == floor == ceiling else d.absorption.describe()
        rows.append([reverb.label, text, d.max_order,
                     _ms(d.t20_s, anechoic), _ms(d.t30_s, anechoic)])
        csv_rows.append({"reverb": reverb.label, "absorption": walls,
                         "floor_absorption": floor, "ceiling_absorption": ceiling,
                         "image_order": d.max_order, "t20_s": d.t20_s, "t30_s": d.t30_s})
    header = ("room", "energy absorption", "image order", "T20 [ms]", "T30 [ms]")
    return markdown_table(header, rows), csv_rows


def _surface_values(absorption: Absorption) -> tuple[float, float, float]:
    """(walls, floor, ceiling) energy absorption [1]."""
    if isinstance(absorption, SurfaceAbsorption):
        return absorption.walls, absorption.floor, absorption.ceiling
    return absorption, absorption, absorption


def _ms(value: float, anechoic: bool = False) -> str:
    if anechoic:
        return "0 (anechoic)"
    return "–" if not math.isfinite(value) else f"{value * 1e3:.0f}"


def _starts_array(records: Sequence[RunRecord]) -> np.ndarray:
    return np.array([r.start.as_array() for r in records]).reshape(-1, 3)


def _campaign_markdown(title: str, intro: str, groups: dict[str, list[RunRecord]]) -> str:
    all_records = [r for rs in groups.values() for r in rs]
    failures = failure_rows(all_records)
    parts = [f"# {title}", "", intro, "", SUCCESS_TEXT, "",
             markdown_table(SUCCESS_HEADER, success_rows(list(groups.items()))), "",
             SAFETY_TEXT, "", safety_text(all_records)]
    if failures:
        parts += ["", "Failed runs (τ statistics against the true near-field τ along the run):",
                  "", markdown_table(FAILURE_HEADER, failures)]
    return "\n".join(parts)


def _rates(groups: dict[str, list[RunRecord]]) -> dict[str, float]:
    return {name: condition_stats(rs)["rate"] for name, rs in groups.items()}


def run_fig4(opts: ExperimentOptions) -> ExperimentResult:
    """99 starts (uniform, sources in front), home M(2.25, 1), -5 deg, gamma 1 / 0.9 / 0.8 / 0.7."""
    started = time.perf_counter()
    setup3 = Setup(control=opts.control(), sample_rate=opts.sample_rate)
    sources = np.array([s.position for s in setup3.sources()])
    starts = uniform_starts(opts.n_starts(99, 3), sources, FIG4_HOME, opts.seed)
    reverbs = [Reverb(gamma=g) for g in PAPER_GAMMAS]
    plan = [(replace(setup3, reverb=r).condition(r.label, FIG4_HOME, opts.seed), starts)
            for r in reverbs]
    groups = run_conditions(plan, opts, "fig4")
    panels = [(name, _starts_array(rs), np.array([r.success for r in rs]))
              for name, rs in groups.items()]
    png = plots.success_map_figure(opts.path("fig4.png"), ROOM_XY, sources, FIG4_HOME, panels)
    csv = write_csv(opts.path("fig4_runs.csv"), [r.row() for rs in groups.values() for r in rs])
    rt_md, rt_rows = _rt60_table(reverbs, opts)
    rt_csv = write_csv(opts.path("fig4_rt60.csv"), rt_rows)
    intro = (f"{len(starts)} starts drawn uniformly (scrambled Halton, seed {opts.seed}) over "
             "the half of the room that faces the sources (y ≤ 2.25 m), ≥ 0.35 m from the walls, "
             "≥ 0.6 m from the sources, ≥ 0.3 m from the home; θ uniform in the part of "
             "−30…30° that keeps every source ≥ 20° off the microphone axis (front half plane). "
             "Home M(2.25, 1), θ* = −5°; SNR 20 dB; "
             f"{opts.law_text()}.")
    md = _campaign_markdown("Fig. 4: robustness to reverberation", intro, groups)
    md += "\n\nReverberation of each γ, measured on the simulated RIRs at the home " \
          "(Schroeder backward integration, mean over sources and microphones):\n\n" + rt_md
    return finish(opts, "fig4", md, (png, csv, rt_csv), started, _rates(groups))


def _rooms_plan(opts: ExperimentOptions) -> list[tuple[Condition, Sequence[Pose2D]]]:
    four = Setup(n_sources=4, sample_rate=opts.sample_rate)
    sources4 = np.array([s.position for s in four.sources()])
    starts = uniform_starts(opts.n_starts(99, 2), sources4, FIG4_HOME, opts.seed)
    offsets = UNICYCLE_OFFSETS_QUICK_M if opts.quick else UNICYCLE_OFFSETS_M
    line = forward_line_starts(FIG4_HOME, np.array(offsets))
    plan = []
    for reverb in ROOM_REVERBS:
        for n in (3, 4):
            for base, base_starts in ((DriveModel.HOLONOMIC, starts), (DriveModel.UNICYCLE, line)):
                setup = Setup(reverb=reverb, n_sources=n, base=base,
                              control=opts.control(), sample_rate=opts.sample_rate,
                              identification_s=ROOM_IDENTIFICATION_S,
                              identification_gap_s=ROOM_IDENTIFICATION_GAP_S)
                name = f"{reverb.label}, {n} sources, {base.value}"
                plan.append((setup.condition(name, FIG4_HOME, opts.seed), base_starts))
    return plan


def run_rooms(opts: ExperimentOptions) -> ExperimentResult:
    """Fig. 4 at RT60 150 / 300 ms, 3 and 4 sources, holonomic and unicycle bases."""
    started = time.perf_counter()
    plan = _rooms_plan(opts)
    groups = run_conditions(plan, opts, "rooms")
    sources4 = np.array([s.position for s in Setup(n_sources=4).sources()])
    panels = [(name.replace(", holonomic", ""), _starts_array(rs),
               np.array([r.success for r in rs]))
              for name, rs in groups.items() if name.endswith("holonomic")]
    png = plots.success_map_figure(opts.path("rooms.png"), ROOM_XY, sources4, FIG4_HOME, panels)
    csv = write_csv(opts.path("rooms_runs.csv"), [r.row() for rs in groups.values() for r in rs])
    rt_md, rt_rows = _rt60_table(list(ROOM_REVERBS), opts)
    rt_csv = write_csv(opts.path("rooms_rt60.csv"), rt_rows)
    files = [png, csv, rt_csv, *_failure_trace(plan, groups, opts)]
    offsets = UNICYCLE_OFFSETS_QUICK_M if opts.quick else UNICYCLE_OFFSETS_M
    intro = ("Holonomic: starts drawn as in Fig. 4 but feasible for all four sources (S4 at "
             "(0.6, 2.6) m), the same starts with 3 and 4 sources. Unicycle: starts on the "
             "home's forward axis (behind and ahead, offsets "
             f"{', '.join(f'{o:g}' for o in offsets)} m) "
             "with the home heading: the only homes a differential drive can reach with this "
             f"law (Brockett's condition). {opts.law_text()}. Identification: each "
             f"source's {ROOM_IDENTIFICATION_S:g} s slot starts with "
             f"{ROOM_IDENTIFICATION_GAP_S:g} s of silence, so that its onset's TDOA picks its "
             "direct path (the runs' time limit starts after it).")
    md = _campaign_markdown("Harder rooms, a fourth source, a unicycle base", intro, groups)
    md += "\n\nReverberation measured on the simulated RIRs at the home:\n\n" + rt_md
    return finish(opts, "rooms", md, tuple(files), started, _rates(groups))


def _failure_trace(plan, groups, opts: ExperimentOptions) -> list:
    """Re-run (same seed: deterministic) the first failed holonomic run of the hardest room and
    plot its tau errors: the evidence of what limits success there."""
    for cond, _ in reversed(plan):
        failed = [r for r in groups[cond.name] if not r.success]
        if cond.settings.base.model is DriveModel.HOLONOMIC and failed:
            r = failed[0]
            spec = make_specs(cond, teach(cond), [r.start], opts.seed, keep_run=True)[0]
            spec = replace(spec, index=r.index, seed=opts.seed * 1000 + r.index)
            run = run_spec(spec).run
            err = (run.taus - run.true_taus) * 1e6
            title = f"{cond.name}, run {r.index}: measured - true tau"
            return [plots.tau_error_figure(opts.path("rooms_tau_error.png"), run.times, err,
                                           title)]
    return []


def run_distance(opts: ExperimentOptions) -> ExperimentResult:
    """ell from an online estimate vs ell* vs the true ell: typical task and a campaign."""
    started = time.perf_counter()
    _, files, traj_md = distance_trajectories(opts)
    setups = distance_setups(sample_rate=opts.sample_rate)
    sources = np.array([s.position for s in setups[0][1].sources()])
    starts = uniform_starts(opts.n_starts(30, 2), sources, FIG4_HOME, opts.seed)
    plan = [(s.condition(name, FIG4_HOME, opts.seed), starts) for name, s in setups]
    groups = run_conditions(plan, opts, "distance")
    csv = write_csv(opts.path("distance_runs.csv"),
                    [r.row() for rs in groups.values() for r in rs])
    intro = (f"γ = 0.7, SNR 20 dB. Typical task (Fig. 3) and {len(starts)} Fig. 4 starts "
             "(home M(2.25, 1), −5°) with three ways of filling ℓ in the interaction matrix.\n\n"
             + traj_md)
    md = _campaign_markdown("Online distance estimation", intro, groups)
    return finish(opts, "distance", md, (*files, csv), started, _rates(groups))

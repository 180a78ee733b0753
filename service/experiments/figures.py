"""Single-task experiments: Fig. 3 (typical homing), Fig. 5 (interaction-matrix strategies) and
the online distance estimate, all on the paper's typical task (start M(2, 0.75), -5 deg; home
M*(3.1, 1.75), 10 deg; gamma 0.7; SNR 20 dB)."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from service.control.config import ControlConfig
from service.control.interaction import InteractionStrategy
from service.experiments import plots
from service.experiments.campaign import RunRecord, execute, make_specs, run_spec, teach
from service.experiments.options import (
    DEFAULT_SAMPLE_RATE,
    ExperimentOptions,
    ExperimentResult,
    finish,
)
from service.experiments.report import markdown_table, safety_text, write_csv
from service.experiments.setup import FIG3_HOME, FIG3_START, Reverb, Setup
from service.geometry import FieldModel, MicPair, directions_and_distances, ideal_tau
from service.messages import Pose2D
from service.scene import DEFAULT_SCENE, PoseConfig
from service.simulation.closed_loop import DistanceMode, LoopRun
from service.simulation.ideal import IdealLoopSettings, run_ideal_homing

ROOM_XY = DEFAULT_SCENE.room_size[:2]
CURRENT = ControlConfig(strategy=InteractionStrategy.CURRENT)


def _sources(setup: Setup) -> np.ndarray:
    return np.array([s.position for s in setup.sources()])


def _time_series_rows(label: str, run: LoopRun, tau_star: np.ndarray) -> list[dict[str, object]]:
    rows = []
    for k, t in enumerate(run.times):
        row: dict[str, object] = {"run": label, "t_s": round(float(t), 4)}
        row.update(zip(("x_m", "y_m", "theta_rad"), np.round(run.poses[k], 5), strict=True))
        for i in range(run.taus.shape[1]):
            row[f"tau{i + 1}_us"] = round(float(run.taus[k, i]) * 1e6, 3)
            row[f"true_tau{i + 1}_us"] = round(float(run.true_taus[k, i]) * 1e6, 3)
            row[f"tau{i + 1}_star_us"] = round(float(tau_star[i]) * 1e6, 3)
        row.update(zip(("v_x", "v_y", "w_z"), np.round(run.twists[k], 5), strict=True))
        row["state"] = run.states[k]
        rows.append(row)
    return rows


def _single_runs(setups: list[tuple[str, Setup]], opts: ExperimentOptions) -> list[RunRecord]:
    """Teach once (the room is the same for every set-up) and run the typical task per set-up."""
    first = setups[0][1].condition("teach", FIG3_HOME, opts.seed)
    taught = teach(first)
    specs = [
        make_specs(s.condition(name, FIG3_HOME, opts.seed), taught, [FIG3_START], opts.seed,
                   keep_run=True)[0]
        for name, s in setups
    ]
    return execute(run_spec, specs, opts.workers, "runs")


def _outcome(record: RunRecord) -> str:
    verdict = "success" if record.success else f"FAILURE ({record.failure})"
    conv = (f", ran to the {record.sim_time_s:.0f} s limit" if record.converged_at_s is None
            else f", converged at {record.converged_at_s:.1f} s")
    return (f"{verdict}: final error {100 * record.position_error_m:.2f} cm, "
            f"{record.heading_error_deg:.2f}°{conv} ({record.wall_s:.1f} s wall); "
            f"{record.safety.outcome()}")


def run_fig3(opts: ExperimentOptions) -> ExperimentResult:
    """The typical homing task, by default with the real interaction matrix L(s, ell)."""
    started = time.perf_counter()
    setup = Setup(reverb=Reverb(gamma=0.7), control=opts.control(), sample_rate=opts.sample_rate)
    record = _single_runs([("fig3", setup)], opts)[0]
    run = record.run
    assert run is not None
    error_us = np.linalg.norm(run.taus - record.tau_star, axis=1) * 1e6
    png = plots.trajectory_figure(
        opts.path("fig3.png"), ROOM_XY, _sources(setup), FIG3_HOME, FIG3_START, run.times,
        run.poses, error_us, run.twists,
        f"Fig. 3 task, gamma 0.7, SNR 20 dB, {opts.strategy.value} interaction matrix")
    rows = _time_series_rows("fig3", run, record.tau_star)
    csv = write_csv(opts.path("fig3_timeseries.csv"), rows)
    md = "\n".join([
        "# Fig. 3: typical homing task",
        "",
        "Start M(2, 0.75), θ = −5°; home M*(3.1, 1.75), θ* = 10°; γ = 0.7; SNR 20 dB; "
        f"interaction matrix {opts.law_text()}; τ* taught in the room.",
        "",
        f"Result: {_outcome(record)}.",
        "",
        f"τ* − true τ at the home [µs]: {_fmt_us(record.tau_star - _home_tau(setup))}",
        "",
        safety_text([record]),
    ])
    return finish(opts, "fig3", md, (png, csv), started, {"fig3": float(record.success)})


def _home_tau(setup: Setup) -> np.ndarray:
    return ideal_tau(FIG3_HOME, _sources(setup), MicPair(0.2), FieldModel.NEAR)


def _ideal_poses(strategy: InteractionStrategy) -> np.ndarray:
    scene = DEFAULT_SCENE.model_copy(update={
        "home": PoseConfig(x=FIG3_HOME.x, y=FIG3_HOME.y, theta_deg=math.degrees(FIG3_HOME.theta)),
        "start": PoseConfig(x=FIG3_START.x, y=FIG3_START.y,
                            theta_deg=math.degrees(FIG3_START.theta)),
    })
    control = ControlConfig(strategy=strategy)
    return run_ideal_homing(control, scene, IdealLoopSettings(field_model=FieldModel.NEAR)).poses


def run_fig5(opts: ExperimentOptions) -> ExperimentResult:
    """The typical task with the four interaction-matrix strategies (true ell where needed)."""
    started = time.perf_counter()
    base = Setup(reverb=Reverb(gamma=0.7), sample_rate=opts.sample_rate)
    setups = [(s.value, replace(base, control=ControlConfig(strategy=s)))
              for s in InteractionStrategy]
    records = _single_runs(setups, opts)
    curves = [(_STRATEGY_LABEL[InteractionStrategy(r.condition)], r.run.poses,
               _ideal_poses(InteractionStrategy(r.condition))) for r in records if r.run]
    png = plots.strategies_figure(opts.path("fig5.png"), ROOM_XY, _sources(base), FIG3_HOME,
                                  FIG3_START, curves)
    rows = [row for r in records if r.run for row in _time_series_rows(
        r.condition, r.run, r.tau_star)]
    csv = write_csv(opts.path("fig5_timeseries.csv"), rows)
    table = [[_STRATEGY_LABEL[InteractionStrategy(r.condition)], _outcome(r),
              f"{_path_length(r.run.poses):.2f}"] for r in records if r.run]
    md = "\n".join([
        "# Fig. 5: interaction-matrix strategies",
        "",
        "Typical task (Fig. 3), γ = 0.7, SNR 20 dB; L(s, ℓ) and the mean use the true ℓ.",
        "",
        markdown_table(("strategy", "result", "path length [m]"), table),
        "",
        safety_text(records),
    ])
    return finish(opts, "fig5", md, (png, csv), started,
                   {r.condition: float(r.success) for r in records})


_STRATEGY_LABEL = {
    InteractionStrategy.CURRENT: "L(s, ell)",
    InteractionStrategy.DESIRED_DISTANCE: "L(s, ell*)",
    InteractionStrategy.DESIRED: "L(s*, ell*)",
    InteractionStrategy.MEAN: "(L(s, ell) + L(s*, ell*)) / 2",
}


def _path_length(poses: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(poses[:, :2], axis=0).T)))


def _true_distances(run: LoopRun, sources: np.ndarray) -> np.ndarray:
    return np.array([directions_and_distances(Pose2D(*p), sources)[1] for p in run.poses])


def _fmt_us(values: np.ndarray) -> str:
    return ", ".join(f"{v * 1e6:+.1f}" for v in values)


DISTANCE_VARIANTS = (
    ("L(s, ell) true ell", InteractionStrategy.CURRENT, DistanceMode.TRUE),
    ("L(s, ell_hat) online estimate", InteractionStrategy.CURRENT, DistanceMode.ESTIMATED),
    ("L(s, ell*)", InteractionStrategy.DESIRED_DISTANCE, DistanceMode.DESIRED),
)


def distance_setups(
    gamma: float = 0.7, sample_rate: int = DEFAULT_SAMPLE_RATE
) -> list[tuple[str, Setup]]:
    """The three ways of filling ell in the interaction matrix, same room and law otherwise."""
    return [
        (label, Setup(reverb=Reverb(gamma=gamma), control=ControlConfig(strategy=strategy),
                      distance_mode=mode, sample_rate=sample_rate))
        for label, strategy, mode in DISTANCE_VARIANTS
    ]


def distance_trajectories(opts: ExperimentOptions) -> tuple[list[RunRecord], tuple, str]:
    """Typical task with each distance variant: trajectory and ell_hat figures, CSV, table."""
    setups = distance_setups(sample_rate=opts.sample_rate)
    records = _single_runs(setups, opts)
    sources = _sources(setups[0][1])
    curves = [(r.condition, r.run.poses, None) for r in records if r.run]
    traj = plots.strategies_figure(opts.path("distance_trajectories.png"), ROOM_XY, sources,
                                   FIG3_HOME, FIG3_START, curves)
    files = [traj]
    estimated = next(r for r in records if r.run and r.run.distance_estimates is not None)
    run = estimated.run
    true = _true_distances(run, sources)
    _, ell_star = directions_and_distances(FIG3_HOME, sources)
    files.append(plots.distance_figure(opts.path("distance_estimate.png"), run.times,
                                       run.distance_estimates, true, ell_star))
    rows = [{"t_s": round(float(t), 4),
             **{f"ell_hat{i + 1}_m": round(float(v), 4) for i, v in enumerate(est)},
             **{f"ell_true{i + 1}_m": round(float(v), 4) for i, v in enumerate(tr)}}
            for t, est, tr in zip(run.times, run.distance_estimates, true, strict=True)]
    files.append(write_csv(opts.path("distance_estimate.csv"), rows))
    final_err = np.abs(run.distance_estimates[-1] - true[-1]) / true[-1]
    md = markdown_table(("ell in L", "typical task (Fig. 3)", "path length [m]"),
                        [[r.condition, _outcome(r), f"{_path_length(r.run.poses):.2f}"]
                         for r in records if r.run])
    md += "\n\n" + safety_text(records)
    md += ("\n\nOnline estimate at the end of the typical task: relative error "
           + ", ".join(f"S{i + 1} {100 * e:.0f} %" for i, e in enumerate(final_err))
           + f" (prior: mean ell* = {np.mean(ell_star):.2f} m for every source).")
    return records, tuple(files), md

"""Campaign machinery on the real acoustic closed loop: determinism per seed, the CI quick
variant of Fig. 4 (convergence checked), the CLI."""

from __future__ import annotations

import csv
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from service.cli import main
from service.experiments import ExperimentOptions
from service.experiments.campaign import execute, make_specs, run_spec, teach
from service.experiments.campaigns import run_fig4
from service.experiments.figures import CURRENT
from service.experiments.setup import FIG3_HOME, FIG3_START, Reverb, Setup


@pytest.fixture(scope="module")
def short_condition():
    setup = Setup(reverb=Reverb(gamma=0.9), control=CURRENT)
    cond = setup.condition("short", FIG3_HOME, seed=5)
    return replace(cond, settings=replace(cond.settings, max_time_s=1.5))


@pytest.mark.timeout(60)
def test_workers_run_one_blas_thread_each_unless_the_user_says(monkeypatch) -> None:
    # N workers on N cores, each with a multi-threaded OpenBLAS, halve the campaign throughput
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("MKL_NUM_THREADS", "3")
    names = ["OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"]
    assert execute(os.getenv, names, 2, "env") == ["1", "1", "3"]
    assert "OPENBLAS_NUM_THREADS" not in os.environ  # this process is left as it was


@pytest.mark.timeout(60)
def test_a_run_is_deterministic_for_its_seed_in_any_process(short_condition) -> None:
    taught = teach(short_condition)
    spec = make_specs(short_condition, taught, [FIG3_START], seed=2, keep_run=True)[0]
    here = run_spec(spec)
    spawned = execute(run_spec, [spec, replace(spec, seed=spec.seed + 1)], 2, "test")
    np.testing.assert_array_equal(here.run.poses, spawned[0].run.poses)
    np.testing.assert_array_equal(here.run.taus, spawned[0].run.taus)
    assert not np.array_equal(here.run.taus, spawned[1].run.taus)  # another seed, other noise
    moved = np.hypot(*(here.run.poses[-1, :2] - here.run.poses[0, :2]))
    assert moved > 0.05  # it servoed towards the home for 1.5 s


@pytest.mark.timeout(90)
def test_quick_fig4_converges_at_every_paper_gamma(tmp_path: Path) -> None:
    result = run_fig4(ExperimentOptions(tmp_path, workers=2, quick=True, starts=2))
    rows = list(csv.DictReader((tmp_path / "fig4_runs.csv").open()))
    assert len(rows) == 8  # 2 starts x 4 gammas
    for row in rows:
        # at 48 kHz every run, down to gamma 0.7, brings the mic frame from >= 0.3 m away to
        # within 5 cm and 2 deg, and the supervisor declares it CONVERGED before the limit
        assert int(row["success"]), row
        assert float(row["position_error_m"]) < 0.05, row
        assert float(row["heading_error_deg"]) < 2.0, row
        assert row["converged_at_s"] != "", row
        assert float(row["max_excursion_m"]) >= float(row["start_error_m"]) >= 0.3, row
        assert (row["final_state"], row["final_reason"]) == ("converged", "converged"), row
    assert set(result.rates) == {"gamma 1", "gamma 0.9", "gamma 0.8", "gamma 0.7"}
    assert (tmp_path / "fig4.png").stat().st_size > 10_000
    summary = (tmp_path / "fig4_summary.md").read_text()
    assert "T30" in summary
    assert "Safety: 8 run(s); 0 end farther from home than they started; 0 do not home" in summary


def test_cli_rejects_bad_workers(tmp_path: Path, capsys) -> None:
    code = main(["experiment", "fig3", "--out", str(tmp_path), "--workers", "0"])
    assert code == 2
    assert "workers" in capsys.readouterr().err


def test_cli_names_are_the_experiments() -> None:
    from service.cli.cmd_experiment import NAMES
    from service.experiments import EXPERIMENTS

    assert set(NAMES) == set(EXPERIMENTS)


def test_cli_strategies_are_the_interaction_strategies(tmp_path: Path, capsys) -> None:
    from service.cli.cmd_experiment import STRATEGIES
    from service.control.interaction import InteractionStrategy

    assert tuple(s.value for s in InteractionStrategy) == STRATEGIES
    with pytest.raises(SystemExit) as stop:  # a usage error: argparse exits, one line
        main(["experiment", "fig4", "--out", str(tmp_path), "--strategy", "nearest"])
    assert stop.value.code == 2
    assert "--strategy" in capsys.readouterr().err


def test_campaign_conditions_use_the_chosen_law(tmp_path: Path) -> None:
    from service.control.interaction import InteractionStrategy
    from service.experiments.campaigns import _rooms_plan

    law = InteractionStrategy.DESIRED_DISTANCE
    plan = _rooms_plan(ExperimentOptions(tmp_path, quick=True, strategy=law))
    assert {cond.control.strategy for cond, _ in plan} == {law}
    default = _rooms_plan(ExperimentOptions(tmp_path, quick=True))
    assert {cond.control.strategy for cond, _ in default} == {InteractionStrategy.CURRENT}
    assert "ℓ*" in ExperimentOptions(tmp_path, strategy=law).law_text()


def test_cli_rejects_a_bad_sample_rate(tmp_path: Path, capsys) -> None:
    code = main(["experiment", "fig3", "--out", str(tmp_path), "--sample-rate", "1000"])
    assert code == 2
    assert "sample rate" in capsys.readouterr().err


def test_setup_scales_the_gcc_window_with_the_sample_rate() -> None:
    for rate in (16000, 48000):
        setup = Setup(sample_rate=rate)
        gcc = setup.tdoa().gcc
        assert setup.room_config().sample_rate == rate
        assert gcc.frame_length / rate == pytest.approx(0.128)  # the same 128 ms window
        assert gcc.hop / rate == pytest.approx(0.032)  # and 32 ms hop at every rate
        assert gcc.band_hz == (50.0, rate / 2)

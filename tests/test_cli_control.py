"""The control-core commands, run as a user runs them (a subprocess of the console script)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.helpers.cli import aural


def test_simulate_ideal_json_summary() -> None:
    result = aural("simulate", "--ideal", "--strategy", "mean", "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["converged"] is True
    assert summary["strategy"] == "mean"
    assert summary["final_position_error_m"] <= 1e-3
    assert summary["final_heading_error_deg"] <= 0.1
    assert summary["steps"] > 0 and summary["sim_time_s"] > 0


def test_analyze_reports_rank_and_verdict() -> None:
    result = aural(
        "analyze",
        "--sources",
        "4.232,2.734;2.969,3.244;1.869,3.326",
        "--pose",
        "3.1,1.75,10",
        "--json",
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["rank"] == 3 and report["singular"] is False
    assert report["determinant"] == pytest.approx(-0.2083, abs=1e-3)
    assert report["singular_circle_distance_m"] > 1.0


@pytest.mark.parametrize(
    "args",
    [
        ("analyze", "--sources", "1,2;3", "--pose", "0,0,0"),
        ("analyze", "--sources", "1,2", "--pose", "0,nan,0"),
        ("analyze", "--sources", "0,0", "--pose", "0,0,0"),
        ("simulate", "--ideal", "--gain", "-1"),
        ("simulate", "--ideal", "--strategy", "bogus"),
        ("simulate",),
    ],
)
def test_user_mistakes_give_one_line_and_exit_2(args: tuple[str, ...]) -> None:
    result = aural(*args)
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1, result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize(("user", "expected"), [(None, "1"), ("2", "2")])
def test_the_command_runs_one_blas_thread_unless_the_user_says(user, expected) -> None:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    if user is not None:
        env["OPENBLAS_NUM_THREADS"] = user
    probe = "import service.cli, numpy, os; print(os.environ['OPENBLAS_NUM_THREADS'])"
    out = subprocess.run(
        [sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == expected

"""The safety property of a closed-loop run (``service.simulation.safety``): start, final and
largest distance from home, and the summary that names the runs violating it."""

from __future__ import annotations

import math

import pytest

from service.messages import Pose2D
from service.simulation.safety import run_safety, safety_summary

HOME = Pose2D(1.0, 1.0, 0.0)
START = Pose2D(2.0, 1.0, 0.0)


def test_start_final_and_largest_distance_from_home() -> None:
    s = run_safety(START, HOME, [(2.0, 1.5, 0.1), (1.0, 1.02, 0.0)], True, "converged",
                   "converged")
    assert s.start_error_m == pytest.approx(1.0)
    assert s.final_error_m == pytest.approx(0.02)
    assert s.max_excursion_m == pytest.approx(math.hypot(1.0, 0.5))
    assert not s.farther and not s.unsafe_miss
    never_moved = run_safety(START, HOME, [], False, "hold", "integrity", "integrity: S1")
    assert never_moved.final_error_m == never_moved.max_excursion_m == pytest.approx(1.0)
    assert not never_moved.farther and not never_moved.unsafe_miss


def test_the_summary_counts_and_names_the_runs_that_violate_the_property() -> None:
    homed = run_safety(START, HOME, [(1.0, 1.01)], True, "converged", "converged")
    away = run_safety(START, HOME, [(2.5, 1.0)], False, "hold", "integrity", "integrity: S2")
    driving = run_safety(START, HOME, [(1.5, 1.0)], False, "servoing", "none")
    lines = safety_summary([("a, run 0", homed), ("a, run 1", away), ("b, run 0", driving)])
    assert lines[0] == ("Safety: 3 run(s); 1 end farther from home than they started; 2 do not "
                        "home, 1 of them not held.")
    assert lines[1].startswith("- farther: a, run 1: start 1.00 m, end 1.50 m")
    assert "hold (integrity: S2)" in lines[1]
    assert lines[3] == ("- not homed, NOT HELD: b, run 0: start 1.00 m, end 0.50 m, farthest "
                        "1.00 m; servoing (none)")

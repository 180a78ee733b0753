"""``aural-servo bench daemon``'s replay figure: the median of several runs, and its range."""

from __future__ import annotations

import pytest

from service.bench.bench_daemon import replay_line
from service.cli import main
from service.replay import ReplaySummary


def _replay(wall_s: float) -> ReplaySummary:
    return ReplaySummary(hops=1875, audio_s=60.0, wall_s=wall_s, setup_s=0.004)


def test_the_median_run_is_printed_with_the_range_of_all() -> None:
    runs = [_replay(w) for w in (0.30, 0.18, 0.24, 0.20, 0.19)]  # 200, 333, 250, 300, 316x
    line = replay_line(runs)
    assert line.startswith("replay: 60.0 s of audio in 0.20 s = 300x real time, ")
    assert "median of 5 runs (200-333x)" in line
    assert line.endswith("+ 4 ms of set-up")


def test_an_even_count_prints_the_slower_of_the_middle_two() -> None:
    line = replay_line([_replay(w) for w in (0.20, 0.30)])  # 300, 200x
    assert line.startswith("replay: 60.0 s of audio in 0.30 s = 200x real time, ")
    line = replay_line([_replay(w) for w in (0.20, 0.24, 0.30, 0.18)])  # 300, 250, 200, 333x
    assert "= 250x real time, median of 4 runs (200-333x)" in line


def test_one_run_is_printed_as_it_is() -> None:
    line = replay_line([_replay(0.25)])
    assert line == "replay: 60.0 s of audio in 0.25 s = 240x real time, + 4 ms of set-up"


def test_no_replay_run_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "daemon", "--replay-runs", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["aural-servo bench daemon: error: --replay-runs must be at least 1, got 0"]

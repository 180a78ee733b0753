"""The home file is versioned and validated on load."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from service.errors import HomeFileError
from service.home import HomeFile, load_home, save_home


def example_home() -> HomeFile:
    return HomeFile(
        created_utc="2026-12-13T06:00:00Z",
        spacing_m=0.2,
        speed_of_sound=343.0,
        sample_rate=16000,
        tau_star_s=(5e-4, 5e-5, -2.7e-4),
        tau_spread_s=(1e-6, 1e-6, 2e-6),
        condition_number=10.6,
    )


def test_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "home.json"
    save_home(example_home(), path)
    assert load_home(path) == example_home()


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"version": 2}, "version 2"),
        ({"tau_star_s": [1e-3, 0, 0]}, "exceeds"),
        ({"tau_spread_s": [1e-6]}, "differ in length"),
        ({"sample_rate": "fast"}, "sample_rate"),
        ({"unknown": 1}, "unknown"),
    ],
)
def test_invalid_files_are_refused_with_the_file_named(tmp_path: Path, edit, message) -> None:
    raw = json.loads(example_home().model_dump_json())
    raw.update(edit)
    path = tmp_path / "home.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(HomeFileError, match=message) as info:
        load_home(path)
    assert str(path) in str(info.value)


def test_missing_and_garbage_files(tmp_path: Path) -> None:
    with pytest.raises(HomeFileError, match="no such home file"):
        load_home(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(HomeFileError, match="not a readable JSON"):
        load_home(tmp_path / "bad.json")


@pytest.mark.parametrize(
    ("spacing", "rate", "n", "message"),
    [(0.25, 16000, 3, "spacing"), (0.2, 48000, 3, "Hz"), (0.2, 16000, 4, "sources")],
)
def test_mismatch_with_the_configuration(spacing, rate, n, message) -> None:
    with pytest.raises(HomeFileError, match=message):
        example_home().check_matches(spacing, rate, n, origin="h.json")

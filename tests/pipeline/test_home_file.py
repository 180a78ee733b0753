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


@pytest.mark.parametrize("speed", [300.0, 343.5, 350.0])
def test_a_home_taught_at_another_speed_of_sound_is_refused(speed: float) -> None:
    """tau* scales with d / c: a home taught at c = 300 m/s is another home at 343 m/s."""
    home = example_home().model_copy(update={"speed_of_sound": 300.0 if speed != 300 else 343.0})
    with pytest.raises(HomeFileError) as info:
        home.check_matches(0.2, 16000, 3, origin="h.json", speed_of_sound=speed)
    message = str(info.value)
    assert message.startswith("h.json: taught with speed of sound ") and "\n" not in message
    assert f"{home.speed_of_sound} m/s" in message and f"{speed} m/s" in message
    assert "microphones.speed_of_sound" in message


def test_the_speed_of_sound_is_compared_to_float_rounding() -> None:
    """343 m/s written by one tool and read back as 343.00000000001 is the same speed."""
    example_home().check_matches(0.2, 16000, 3, origin="h.json", speed_of_sound=343.0 + 1e-9)
    example_home().check_matches(0.2, 16000, 3, origin="h.json", speed_of_sound=343.0)


@pytest.mark.parametrize(
    ("key", "value"),
    [("speed_of_sound", "Infinity"), ("spacing_m", "NaN"), ("condition_number", "NaN"),
     ("desired_distance_m", "[1.5, Infinity, 1.5]")],
)
def test_non_finite_numbers_in_a_home_file_are_refused(tmp_path: Path, key: str,
                                                       value: str) -> None:
    """JSON readers take NaN and Infinity; a home file must not."""
    raw = json.loads(example_home().model_dump_json())
    raw[key] = "@"
    path = tmp_path / "home.json"
    path.write_text(json.dumps(raw).replace('"@"', value))
    with pytest.raises(HomeFileError, match=f"{key}.*finite number") as info:
        load_home(path)
    assert str(path) in str(info.value)

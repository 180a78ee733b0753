"""Rough edges a newcomer meets first: ``record --help`` shows the defaults, a replay of a file
too short for one analysis window says so in one line, ``simulate`` runs the daemon's law."""

from __future__ import annotations

import json
from pathlib import Path

from service.config import ServiceConfig
from tests.helpers.bad_inputs import (
    assert_one_line_error,
    cli_inprocess,
    noise,
    write_home,
    write_pcm16,
)


def test_record_help_shows_the_defaults() -> None:
    result = cli_inprocess("record", "--help")
    assert result.returncode == 0
    text = " ".join(result.stdout.split())  # argparse wraps the lines
    for default in ("(default: PCM_16)", "(default: 16000)", "(default: 320)",
                    "(default: 0 1)", "(default: 20)", "(default: 2.0)", "(default: 0)",
                    "(default: fast)", "(default: int16)"):
        assert default in text, default
    assert "(default: None)" not in text and "(default: False)" not in text


def test_replay_of_a_file_shorter_than_one_window_warns_in_one_line(tmp_path: Path) -> None:
    wav = write_pcm16(tmp_path / "short.wav", noise(0.1))  # 1600 frames, the window is 2048
    result = cli_inprocess("replay", str(wav), "--home", str(write_home(tmp_path / "h.json")))
    assert result.returncode == 0 and result.stdout == ""
    assert result.stderr == (
        f"aural-servo replay: warning: {wav} lasts 0.100 s, shorter than one analysis window "
        "(2048 samples = 0.128 s at 16000 Hz): no hop, nothing to print\n"
    )


def test_simulate_runs_the_daemons_default_strategy_and_gain() -> None:
    result = cli_inprocess("simulate", "--ideal", "--json")
    assert result.returncode == 0, result.stderr
    control = ServiceConfig().control
    assert json.loads(result.stdout)["strategy"] == control.strategy.value
    help_text = " ".join(cli_inprocess("simulate", "--help").stdout.split())
    assert "as the daemon's control.strategy" in help_text  # argparse may break the value
    assert f"(default: {control.gain})" in help_text


def test_demo_refuses_gamma_and_rt60_together() -> None:
    # both set the room's reverberation: one would silently win over the other
    result = cli_inprocess("demo", "--gamma", "0.9", "--rt60", "0.2")
    assert_one_line_error(result, "demo", "--gamma and --rt60")
    assert result.returncode == 2

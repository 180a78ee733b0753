"""``aural-servo tdoa FILE.wav``: JSON lines per hop over a recording of the protocol."""

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from service.cli import main

FS = 16000
TAUS = [-300e-6, 100e-6, 400e-6]


def write_protocol(path: Path, mix, stop_last: bool = False) -> None:
    parts = [mix([t], FS, seed=i) for i, t in enumerate(TAUS)]
    together = TAUS[:2] if stop_last else TAUS
    parts.append(mix(together, 3 * FS, seed=9))
    sf.write(str(path), np.concatenate(parts), FS, subtype="FLOAT")


def run_json(capsys, argv: list[str]) -> list[dict]:
    assert main(argv) == 0
    return [json.loads(line) for line in capsys.readouterr().out.splitlines()]


def test_json_lines_give_every_source_in_identification_order(tmp_path, mix, capsys) -> None:
    wav = tmp_path / "rec.wav"
    write_protocol(wav, mix)
    hops = run_json(capsys, ["tdoa", str(wav), "--sources", "3", "--spacing", "0.2",
                             "--identify-seconds", "1", "--json"])
    assert [h["phase"] for h in hops[:1]] == ["identify:S1"] and hops[-1]["phase"] == "track"
    assert all(b["t"] > a["t"] for a, b in itertools.pairwise(hops))
    last = hops[-1]
    assert np.all(np.abs(np.array(last["tau_s"]) - TAUS) < 10e-6)
    assert last["state"] == ["tracking"] * 3 and all(0 < c <= 1 for c in last["confidence"])


def test_a_lost_source_prints_null(tmp_path, mix, capsys) -> None:
    wav = tmp_path / "rec.wav"
    write_protocol(wav, mix, stop_last=True)
    hops = run_json(capsys, ["tdoa", str(wav), "--sources", "3", "--spacing", "0.2",
                             "--identify-seconds", "1", "--json"])
    assert hops[-1]["tau_s"][2] is None and hops[-1]["state"][2] == "lost"
    assert hops[-1]["confidence"][2] == 0


@pytest.mark.parametrize("problem", ["mono", "missing", "short", "config"])
def test_user_mistakes_exit_2_with_one_line(tmp_path, capsys, problem: str) -> None:
    wav = tmp_path / "rec.wav"
    argv = ["tdoa", str(wav), "--sources", "2", "--spacing", "0.2"]
    if problem == "mono":
        sf.write(str(wav), np.zeros(FS, np.float32), FS)
    elif problem == "short":
        sf.write(str(wav), np.zeros((FS, 2), np.float32), FS)
        argv += ["--identify-seconds", "1"]
    elif problem == "config":
        sf.write(str(wav), np.zeros((FS, 2), np.float32), FS)
        cfg = tmp_path / "c.toml"
        cfg.write_text("[gcc]\nhop = -3\n")
        argv += ["--config", str(cfg)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("aural-servo tdoa: error:")


def _echo_slot(rng: np.random.Generator, gap: int, n: int, rate: int) -> np.ndarray:
    """gap samples of -40 dB noise, then a source whose direct path (tau = +10 samples) is
    followed 3 ms later by a 1.5x stronger reflection (tau = -6 samples): in steady state the
    direct path's peak is not the highest."""
    s = rng.standard_normal(gap + n + 400)
    out = 0.01 * rng.standard_normal((gap + n, 2))
    for gain, lags, delay in ((1.0, (0, 10), 0), (1.5, (6, 0), round(3e-3 * rate))):
        for ch, lag in enumerate(lags):
            start = gap + delay + lag
            out[start:, ch] += gain * s[: len(out) - start]
    return out


@pytest.mark.parametrize("gap", ["0", "0.4"])
def test_a_gap_identifies_the_direct_path_not_the_louder_reflection(tmp_path, capsys,
                                                                     gap: str) -> None:
    rate, rng = 48000, np.random.default_rng(5)
    slot = _echo_slot(rng, round(0.4 * rate), round(0.6 * rate), rate)
    together = _echo_slot(rng, 0, 2 * rate, rate)
    wav = tmp_path / "echo.wav"
    sf.write(str(wav), np.concatenate([slot, together]).astype(np.float32), rate, subtype="FLOAT")
    hops = run_json(capsys, ["tdoa", str(wav), "--sources", "1", "--spacing", "0.2",
                             "--identify-seconds", "1", "--gap-seconds", gap, "--json"])
    first_tracked = next(h for h in hops if h["phase"] == "track")["tau_s"][0]
    if gap == "0":  # the reflection's comb misleads the steady-state GCC
        assert abs(first_tracked - 10 / rate) > 40e-6
    else:
        assert first_tracked == pytest.approx(10 / rate, abs=5e-6)


def test_a_gap_longer_than_the_slot_is_one_clear_error(tmp_path, capsys) -> None:
    wav = tmp_path / "rec.wav"
    sf.write(str(wav), np.zeros((4 * FS, 2), np.float32), FS)
    argv = ["tdoa", str(wav), "--sources", "2", "--spacing", "0.2", "--identify-seconds", "1",
            "--gap-seconds", "0.5"]
    assert main(argv) == 2
    assert "--gap-seconds" in capsys.readouterr().err

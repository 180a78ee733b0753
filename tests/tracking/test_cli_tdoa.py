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
    assert [h["phase"] for h in hops[:1]] == ["identify:0"] and hops[-1]["phase"] == "track"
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

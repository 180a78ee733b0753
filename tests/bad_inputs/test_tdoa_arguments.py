"""``aural-servo tdoa``: each mistake one line and exit 2; a service configuration's [tdoa]."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from tests.helpers.cli import aural

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def wav(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("tdoa") / "noise.wav"
    rng = np.random.default_rng(0)
    sf.write(path, rng.normal(0, 0.1, (8000, 2)).astype(np.float32), 16000, subtype="FLOAT")
    return path


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--identify-seconds", "nan"], "--identify-seconds must be >= 0"),
        (["--identify-seconds", "inf"], "--identify-seconds must be >= 0"),
        (["--spacing", "inf"], "--spacing must be a positive distance"),
        (["--gap-seconds", "nan", "--identify-seconds", "1"], "--gap-seconds"),
    ],
)
def test_non_finite_numbers_are_refused(wav: Path, extra: list[str], message: str) -> None:
    spacing = [] if "--spacing" in extra else ["--spacing", "0.2"]
    result = aural("tdoa", str(wav), "--sources", "1", *spacing, *extra)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_a_missing_file_says_so(tmp_path: Path) -> None:
    result = aural("tdoa", str(tmp_path / "nope.wav"), "--sources", "1", "--spacing", "0.2")
    assert result.returncode == 2 and "nope.wav: no such file" in result.stderr


def test_a_service_configuration_gives_its_tdoa_section(wav: Path, tmp_path: Path) -> None:
    ok = aural("tdoa", str(wav), "--sources", "1", "--spacing", "0.2", "--config",
               str(ROOT / "deploy" / "config" / "simulation.toml"))
    assert ok.returncode == 0, ok.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text("[source]\ntype = 'sim'\n[tdoa.gcc]\nhopp = 3\n")
    result = aural("tdoa", str(wav), "--sources", "1", "--spacing", "0.2", "--config", str(bad))
    assert result.returncode == 2 and "tdoa.gcc.hopp: Extra inputs" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1

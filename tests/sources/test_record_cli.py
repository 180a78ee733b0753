"""``aural-servo record`` and ``aural-servo devices`` end to end (in-process and as a program)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from service.cli import main
from tests.helpers.alsa import HAVE_PORTAUDIO, NO_PORTAUDIO_REASON, Devices, FifoWriter


def test_record_sim_writes_the_requested_length(tmp_path: Path, capsys) -> None:
    out = tmp_path / "sim.wav"
    code = main(
        [
            "record",
            "--source",
            "sim",
            "--seconds",
            "0.5",
            "--out",
            str(out),
            "--rt60",
            "0.075",
            "--subtype",
            "FLOAT",
            "--identification",
            "0",
        ]
    )
    assert code == 0
    data, rate = sf.read(out)
    assert rate == 16000 and data.shape == (8000, 2)
    assert 0.01 < np.std(data) < 1.0
    assert "8000 frames" in capsys.readouterr().out


def test_record_wav_copies_and_resamples(tmp_path: Path) -> None:
    source = np.random.default_rng(0).uniform(-0.5, 0.5, (4800, 2))
    sf.write(tmp_path / "in.wav", source, 16000, subtype="FLOAT")
    assert (
        main(
            [
                "record",
                "--source",
                "wav",
                "--path",
                str(tmp_path / "in.wav"),
                "--seconds",
                "1",
                "--out",
                str(tmp_path / "copy.wav"),
                "--subtype",
                "FLOAT",
            ]
        )
        == 0
    )
    copy, _ = sf.read(tmp_path / "copy.wav")
    np.testing.assert_allclose(copy, source, atol=1e-7)  # shorter file: stops at its end
    assert (
        main(
            [
                "record",
                "--source",
                "wav",
                "--path",
                str(tmp_path / "in.wav"),
                "--seconds",
                "0.1",
                "--out",
                str(tmp_path / "low.wav"),
                "--rate",
                "8000",
            ]
        )
        == 0
    )
    assert sf.info(tmp_path / "low.wav").frames == 800


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--source", "wav", "--path", "/no/such.wav"], "/no/such.wav: no such file"),
        (["--source", "wav"], "--source wav needs --path FILE"),
        (["--source", "sim", "--absorption", "1.5"], "invalid source option absorption"),
        (["--source", "sim", "--pose", "9", "9", "0"], "outside the room"),
        (["--source", "sim", "--rt60", "0.15", "--absorption", "0.5"], "rt60_s or absorption"),
    ],
)
def test_record_user_mistakes_are_one_line(tmp_path: Path, capsys, argv, message) -> None:
    code = main(["record", *argv, "--seconds", "0.1", "--out", str(tmp_path / "x.wav")])
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and err.count("\n") == 1


@pytest.mark.parametrize("name", ["x.mp9", "noext"])
def test_record_to_a_name_without_a_known_format_is_one_line(tmp_path: Path, capsys,
                                                             name: str) -> None:
    """soundfile raises TypeError there: it was a 25-line traceback, exit 1."""
    out = tmp_path / name
    code = main(["record", "--source", "sim", "--seconds", "0.1", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert f"{out}: cannot write audio file (No format specified" in err


@pytest.mark.alsa
@pytest.mark.skipif(not HAVE_PORTAUDIO, reason=NO_PORTAUDIO_REASON)
@pytest.mark.timeout(60)
def test_devices_and_record_from_alsa(devices: Devices, tmp_path: Path) -> None:
    frames = np.random.default_rng(5).integers(-20000, 20000, (16000, 2)).astype("<i2")
    devices.start(mics=FifoWriter(devices.fifo("mics"), frames))
    listing = subprocess.run(
        [sys.executable, "-m", "service", "devices"],
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
    ).stdout
    assert "| mics | ALSA | " in listing
    out = tmp_path / "rec.wav"
    assert (
        main(
            [
                "record",
                "--source",
                "alsa",
                "--device",
                "mics",
                "--seconds",
                "0.5",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    recorded, _ = sf.read(out, dtype="int16")
    np.testing.assert_array_equal(recorded, frames[:8000])

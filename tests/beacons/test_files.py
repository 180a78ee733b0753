"""``aural-servo beacons``: the WAV files a user loops on the loudspeakers."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import soundfile

from service.beacons.codes import scaled_code
from service.beacons.config import BeaconsConfig
from service.cli import main
from service.config import load_config

PERIOD = 2048


def config_file(tmp_path: Path, extra: str = "") -> Path:
    path = tmp_path / "beacons.toml"
    path.write_text("[beacons]\nenabled = true\n" + extra)
    return path


def test_writes_one_seamless_16_bit_file_per_source(tmp_path: Path) -> None:
    out = tmp_path / "speakers"
    assert main(["beacons", "--config", str(config_file(tmp_path)), "--out", str(out),
                 "--seconds", "1"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["source_1.wav", "source_2.wav", "source_3.wav"]  # the default room's
    config = BeaconsConfig()
    for k in range(3):
        info = soundfile.info(out / f"source_{k + 1}.wav")
        assert (info.channels, info.samplerate, info.subtype) == (1, 16000, "PCM_16")
        data = soundfile.read(out / f"source_{k + 1}.wav", dtype="int16")[0]
        assert data.size % PERIOD == 0 and data.size >= 16000
        periods = data.reshape(-1, PERIOD)
        assert np.all(periods == periods[0])  # looped, the file repeats with no seam
        looped = np.concatenate([data, data])
        np.testing.assert_array_equal(looped[data.size - PERIOD: data.size + PERIOD],
                                      np.tile(periods[0], 2))
        code = scaled_code(k, config, 16000) * 32767
        assert np.max(np.abs(periods[0] - code)) <= 0.5 + 1e-9  # the code, rounded


def test_the_files_are_the_codes_the_front_end_listens_for(tmp_path: Path) -> None:
    """Played at once, the files are each heard by the matched filter of their own code."""
    from service.beacons.frontend import BeaconFrontEnd
    from service.messages import AudioBlock, TrackState

    out = tmp_path / "speakers"
    config_path = config_file(tmp_path)
    main(["beacons", "--config", str(config_path), "--out", str(out), "--seconds", "1"])
    tracks = [soundfile.read(out / f"source_{k}.wav", dtype="float32")[0] for k in (1, 2, 3)]
    delays = (0, 700, 1400)  # each loudspeaker started at its own time [samples]
    mix = sum(np.roll(t, d) for t, d in zip(tracks, delays, strict=True))
    stereo = np.stack([mix, np.roll(mix, 2)], axis=1)  # every source 2 samples nearer mic 1
    front = BeaconFrontEnd.from_service_config(load_config(config_path))
    hops = front.push(AudioBlock(stereo, 0, 16000, 0.0))
    assert hops
    for t in hops:
        assert [s.state for s in t.sources] == [TrackState.TRACKING] * 3
        np.testing.assert_allclose(t.taus(), 2 / 16000, atol=1e-6)


def test_an_unwritable_folder_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    code = main(["beacons", "--config", str(config_file(tmp_path)), "--out", str(blocker)])
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is not a folder" in err


def test_beacon_mode_ignores_identification_with_one_notice(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = config_file(tmp_path, "[identification]\nseconds_per_source = 3.0\n")
    with caplog.at_level(logging.WARNING, logger="aural_servo.config"):
        config = load_config(path)
    notices = [r.getMessage() for r in caplog.records]
    assert len(notices) == 1 and "[identification] is ignored in beacon mode" in notices[0]
    assert config.source.beacons == config.beacons  # the simulated room loops the codes
    assert config.source.identification_s == 0.0  # ... all from the start

"""Bad audio files given to ``aural-servo replay``: one clear line and exit 2, or a replay whose
every twist is finite. Every file is built here, from noise or a header patched byte by byte."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from tests.helpers.bad_inputs import (
    RATE,
    SAMPLE_RATE_OFFSET,
    assert_one_line_error,
    cli_inprocess,
    data_chunk_offset,
    noise,
    patched,
    write_home,
    write_pcm16,
)


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("audio")


@pytest.fixture(scope="module")
def home(folder: Path) -> Path:
    return write_home(folder / "home.json")


@pytest.fixture(scope="module")
def good_wav(folder: Path) -> Path:
    return write_pcm16(folder / "good.wav", noise(1.0))


def replay(wav: Path, home: Path, *extra: str):
    return cli_inprocess(
        "replay", str(wav), "--home", str(home), "--out", str(wav) + ".jsonl", *extra
    )


def test_corrupt_header(folder: Path, home: Path) -> None:
    wav = folder / "corrupt.wav"
    wav.write_bytes(b"RIFF\x10\x00\x00\x00WAVEfmt garbage" + bytes(100))
    assert_one_line_error(replay(wav, home), "replay", str(wav), "corrupt")


def test_not_audio_at_all(folder: Path, home: Path) -> None:
    wav = folder / "text.wav"
    wav.write_text("this is not a recording\n" * 20)
    assert_one_line_error(replay(wav, home), "replay", "unsupported or corrupt")


def test_truncated_data(folder: Path, home: Path, good_wav: Path) -> None:
    wav = folder / "truncated.wav"
    wav.write_bytes(good_wav.read_bytes()[:20000])  # header says 64000 data bytes
    assert_one_line_error(replay(wav, home), "replay", "truncated", "64000")


def test_huge_claimed_length(folder: Path, home: Path, good_wav: Path) -> None:
    """A data chunk claiming 2 GiB: refused at once, nothing allocated for it."""
    wav = patched(folder / "huge.wav", good_wav, data_chunk_offset(good_wav) + 4, "<I", 0x7FFFFFF0)
    assert_one_line_error(replay(wav, home), "replay", "truncated", str(0x7FFFFFF0))


def test_one_channel(folder: Path, home: Path) -> None:
    wav = folder / "mono.wav"
    sf.write(wav, noise(1.0)[:, 0], RATE, subtype="PCM_16")
    assert_one_line_error(replay(wav, home), "replay", "1 channel")


def test_zero_frames(folder: Path, home: Path) -> None:
    wav = folder / "empty.wav"
    sf.write(wav, np.zeros((0, 2)), RATE, subtype="PCM_16")
    assert_one_line_error(replay(wav, home), "replay", "no audio frames")


def test_zero_bytes(folder: Path, home: Path) -> None:
    wav = folder / "zero_bytes.wav"
    wav.write_bytes(b"")
    assert_one_line_error(replay(wav, home), "replay", "empty file")


def test_missing_file(folder: Path, home: Path) -> None:
    assert_one_line_error(replay(folder / "nowhere.wav", home), "replay", "no such file")


def test_zero_sample_rate(folder: Path, home: Path, good_wav: Path) -> None:
    wav = patched(folder / "rate0.wav", good_wav, SAMPLE_RATE_OFFSET, "<I", 0)
    assert_one_line_error(replay(wav, home), "replay", "corrupt")


@pytest.mark.parametrize("rate", [2, 2**31 - 1])
def test_absurd_sample_rate(folder: Path, home: Path, rate: int) -> None:
    source = write_pcm16(folder / f"short_{rate}.wav", noise(64 / RATE))
    wav = patched(folder / f"rate_{rate}.wav", source, SAMPLE_RATE_OFFSET, "<I", rate)
    assert_one_line_error(replay(wav, home), "replay", "sample rate")


def _taus(log: Path) -> np.ndarray:
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert records
    for record in records:
        assert all(np.isfinite(record["twist"])), record
    return np.array([[np.nan if t is None else t for t in r["tau_s"]] for r in records])


@pytest.mark.parametrize(("subtype", "tolerance_s"), [("DOUBLE", 1e-12), ("PCM_U8", 3e-6)])
def test_other_sample_formats_replay_like_float32(
    folder: Path, home: Path, subtype: str, tolerance_s: float
) -> None:
    """64-bit float replays exactly as float32 (the same values); 8-bit unsigned PCM, with
    48 dB of quantisation noise, gives the same delays within 3 us on this noise pair."""
    rng = np.random.default_rng(4)
    mono = rng.standard_normal(4 * RATE) * 0.2
    delayed = np.roll(mono, 3)  # mic 2 hears it 3 samples later: tau = +187.5 us
    samples = np.clip(np.stack([mono, delayed], axis=1), -0.99, 0.99).astype(np.float32)
    reference = folder / "reference.wav"
    other = folder / f"other_{subtype}.wav"
    sf.write(reference, samples, RATE, subtype="FLOAT")
    sf.write(other, samples, RATE, subtype=subtype)
    one_source = write_home(  # at its home: no command, so no motion prior on the tracker
        folder / "one_source.json", tau_star_s=[3 / RATE], tau_spread_s=[1e-6]
    )
    runs = []
    for wav in (reference, other):
        result = replay(wav, one_source, "--identify-seconds", "1")
        assert result.returncode == 0, result.stderr
        runs.append(_taus(Path(str(wav) + ".jsonl")))
    assert runs[0].shape == runs[1].shape
    settled = runs[0][10:]
    np.testing.assert_allclose(settled, 3 / RATE, atol=3e-6)
    np.testing.assert_allclose(runs[1][10:], settled, atol=tolerance_s)

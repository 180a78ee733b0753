"""Audio-file replay: round trips in every format, resampling that keeps delays, clear errors."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from service.errors import SourceError
from service.sources import WavSourceConfig, make_source
from service.sources.wav import WavSource

FORMATS = [  # (container, subtype, max error [full scale])
    ("WAV", "PCM_16", 1 / 2**15),
    ("WAV", "PCM_24", 1 / 2**23),
    ("WAV", "PCM_32", 1 / 2**31),
    ("WAV", "FLOAT", 0.0),
    ("WAV", "DOUBLE", 2e-8),
    ("FLAC", "PCM_16", 1 / 2**15),
    ("FLAC", "PCM_24", 1 / 2**23),
]


def _read_all(config: WavSourceConfig) -> tuple[np.ndarray, list]:
    with make_source(config) as source:
        blocks = []
        while (block := source.read()) is not None:
            blocks.append(block)
    return np.concatenate([b.samples for b in blocks]), blocks


@pytest.mark.parametrize(("container", "subtype", "tolerance"), FORMATS)
def test_round_trip_in_every_format(
    tmp_path: Path, container: str, subtype: str, tolerance: float
) -> None:
    data = np.random.default_rng(0).uniform(-0.9, 0.9, (5000, 3)).astype(np.float32)
    path = tmp_path / f"x.{container.lower()}"
    sf.write(path, data, 16000, format=container, subtype=subtype)
    got, blocks = _read_all(WavSourceConfig(path=path, channels=(2, 0), block_size=320))
    assert got.dtype == np.float32 and got.shape == (5000, 2)
    assert np.max(np.abs(got - data[:, [2, 0]])) <= tolerance * 1.01
    assert [b.first_sample for b in blocks] == list(range(0, 5000, 320))
    assert all(b.n_frames == 320 for b in blocks[:-1]) and blocks[-1].n_frames == 5000 % 320
    assert {b.sample_rate for b in blocks} == {16000}


@pytest.mark.parametrize("channels", [(0, 1), (1, 0)])
def test_long_stereo_files_read_across_chunks_are_the_file(
    tmp_path: Path, channels: tuple[int, int]
) -> None:
    """Over several read-ahead chunks (a stereo file in its own order is decoded straight into
    the pending buffer, any other choice through a copy), the blocks are the file's frames, and
    a block given out early still holds its frames at the end (blocks are views of buffers
    that a later chunk must not overwrite)."""
    data = np.random.default_rng(1).uniform(-0.9, 0.9, (3 * 65536 + 1234, 2)).astype(np.float32)
    path = tmp_path / "long.wav"
    sf.write(path, data, 16000, subtype="FLOAT")
    got, blocks = _read_all(WavSourceConfig(path=path, channels=channels, block_size=1000))
    want = data[:, list(channels)]
    assert np.array_equal(got, want)
    assert np.array_equal(blocks[0].samples, want[:1000])
    assert all(b.samples.flags.c_contiguous for b in blocks)


def test_resampling_48k_to_16k_keeps_the_inter_channel_delay(tmp_path: Path) -> None:
    fs_in, delay = 48000, 137.3e-6  # not a whole number of samples at either rate
    n = 4 * fs_in
    spectrum = np.fft.rfft(np.random.default_rng(1).standard_normal(n))
    freqs = np.fft.rfftfreq(n, 1 / fs_in)
    spectrum[freqs > 7000] = 0  # the band that survives at 16 kHz
    left = np.fft.irfft(spectrum, n)
    right = np.fft.irfft(spectrum * np.exp(-2j * np.pi * freqs * delay), n)
    stereo = 0.2 * np.column_stack((left, right))
    sf.write(tmp_path / "d.wav", stereo, fs_in, subtype="FLOAT")
    got, _ = _read_all(WavSourceConfig(path=tmp_path / "d.wav", sample_rate=16000))
    assert got.shape[0] == n // 3
    x = got[8000:-8000].astype(float)
    cross = np.conj(np.fft.rfft(x[:, 0])) * np.fft.rfft(x[:, 1])
    f = np.fft.rfftfreq(len(x), 1 / 16000)
    band = (f > 100) & (f < 6000)
    phase = np.unwrap(np.angle(cross[band]))
    slope = np.sum(f[band] * phase) / np.sum(f[band] ** 2)  # phase = -2 pi f delay
    measured = -slope / (2 * np.pi)
    print(f"delay after 48 -> 16 kHz: {measured * 1e6:.4f} us (written {delay * 1e6:.4f} us)")
    assert abs(measured - delay) < 2e-6, f"{measured * 1e6:.3f} us vs {delay * 1e6:.3f} us"


def test_realtime_pacing(tmp_path: Path) -> None:
    sf.write(tmp_path / "p.wav", np.zeros((4800, 2)), 16000)
    start = time.monotonic()
    _, blocks = _read_all(WavSourceConfig(path=tmp_path / "p.wav", realtime=True))
    elapsed = time.monotonic() - start
    assert 0.25 <= elapsed < 1.0  # 15 blocks of 20 ms: the last is due at 0.28 s
    lateness = [b.wall_time - blocks[0].wall_time - b.first_sample / 16000 for b in blocks]
    assert min(lateness) > -1e-3  # never ahead of real time


class _PullTimes(WavSource):
    """The real source, noting when it reads the file."""

    pulls: list[float]

    def _pull(self) -> None:
        self.pulls.append(time.monotonic())
        super()._pull()


def test_realtime_reads_the_file_only_when_the_block_is_due(tmp_path: Path) -> None:
    # a block read ahead, right after the last was handed over, held the GIL while that
    # block's hop was being computed (the runner's processing thread waited ~0.2 ms for it)
    sf.write(tmp_path / "p.wav", np.zeros((3200, 2)), 16000)
    source = _PullTimes(WavSourceConfig(path=tmp_path / "p.wav", realtime=True, block_size=320))
    source.pulls = []
    with source:
        blocks = list(iter(source.read, None))
    assert len(blocks) == 10 and len(source.pulls) >= 10
    t0 = blocks[0].wall_time
    for block, pulled in zip(blocks[1:], source.pulls[1:], strict=False):
        due = t0 + block.first_sample / 16000
        early = due - pulled
        assert early <= 1e-3, f"block at {block.first_sample} read {early:.4f} s early"
        assert block.wall_time >= pulled


def _truncated(tmp_path: Path) -> Path:
    path = tmp_path / "ok.wav"
    sf.write(path, np.zeros((1000, 2)), 16000, subtype="PCM_16")
    raw = path.read_bytes()
    (tmp_path / "cut.wav").write_bytes(raw[: len(raw) // 2])
    return tmp_path / "cut.wav"


def _corrupt_flac(tmp_path: Path) -> Path:
    path = tmp_path / "ok.flac"
    sf.write(path, np.random.default_rng(0).uniform(-1, 1, (20000, 2)), 16000)
    raw = path.read_bytes()
    (tmp_path / "bad.flac").write_bytes(raw[: len(raw) // 2])
    return tmp_path / "bad.flac"


def _empty(tmp_path: Path) -> Path:
    (tmp_path / "empty.wav").write_bytes(b"")
    return tmp_path / "empty.wav"


def _text(tmp_path: Path) -> Path:
    (tmp_path / "t.wav").write_text("not audio" * 50)
    return tmp_path / "t.wav"


def _no_frames(tmp_path: Path) -> Path:
    sf.write(tmp_path / "z.wav", np.zeros((0, 2)), 16000)
    return tmp_path / "z.wav"


def _mono(tmp_path: Path) -> Path:
    sf.write(tmp_path / "mono.wav", np.zeros((100, 1)), 16000)
    return tmp_path / "mono.wav"


@pytest.mark.parametrize(
    ("make", "problem"),
    [
        (lambda d: d / "missing.wav", "no such file"),
        (_empty, r"empty file \(0 bytes\)"),
        (_text, "unsupported or corrupt audio file"),
        (_truncated, "truncated: header declares 4000 data bytes, file holds 1978"),
        (_corrupt_flac, "corrupt or truncated audio data"),
        (_no_frames, "no audio frames"),
        (_mono, r"has 1 channel\(s\), channel index 1 was asked for"),
    ],
)
def test_bad_files_give_a_clear_error_naming_the_file(tmp_path: Path, make, problem: str) -> None:
    path = make(tmp_path)
    with pytest.raises(SourceError, match=problem) as info:
        _read_all(WavSourceConfig(path=path))
    assert str(path) in str(info.value)


def test_importing_sources_needs_no_portaudio() -> None:
    code = (
        "import sys; sys.modules['sounddevice'] = None\n"
        "import service.sources as s\n"
        "from service.sources.alsa import AlsaSource\n"
        "assert 'pyroomacoustics' not in sys.modules\n"
        "try:\n"
        "    s.make_source(s.AlsaSourceConfig())\n"
        "except OSError as e:\n"
        "    print('refused:', e)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "refused: python-sounddevice is not installed" in done.stdout

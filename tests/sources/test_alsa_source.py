"""Live capture through real ALSA devices (the ``file`` PCM plugin fed by FIFOs), no hardware."""

from __future__ import annotations

import time

import numpy as np
import pytest

from service.errors import SourceError
from service.sources import AlsaSourceConfig, make_source
from tests.helpers.alsa import HAVE_PORTAUDIO, NO_PORTAUDIO_REASON, Devices, FifoWriter

pytestmark = [
    pytest.mark.alsa,
    pytest.mark.timeout(60),
    pytest.mark.skipif(not HAVE_PORTAUDIO, reason=NO_PORTAUDIO_REASON),
]


def _noise(seed: int, frames: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(-20000, 20000, (frames, 2)).astype("<i2")


def _read_frames(source, frames: int) -> tuple[np.ndarray, list[int]]:
    blocks = []
    while sum(b.n_frames for b in blocks) < frames:
        blocks.append(source.read())
    return np.concatenate([b.samples for b in blocks]), [b.first_sample for b in blocks]


def test_samples_equal_the_raw_file_and_device_is_chosen_by_name(devices: Devices) -> None:
    from service.sources.alsa import list_input_devices

    data = {name: _noise(seed, 16000) for seed, name in enumerate(("mics", "other", "third"))}
    devices.start(**{name: FifoWriter(devices.fifo(name), x) for name, x in data.items()})
    index = {d["name"]: d["index"] for d in list_input_devices()}["third"]
    for device, name in (("other", "other"), ("mics", "mics"), (index, "third")):
        config = AlsaSourceConfig(device=device, block_size=160)
        with make_source(config) as source:
            got, starts = _read_frames(source, 8000)
            assert source.device_name == name
            assert source.stats.dropped_frames == 0
        assert starts == list(range(0, 8000, 160))
        np.testing.assert_array_equal(got * 32768, data[name][:8000].astype(np.float32))


def test_missing_device_is_a_clear_error(devices: Devices) -> None:
    devices.start(mics=FifoWriter(devices.fifo("mics"), _noise(1, 1600)))
    with pytest.raises(SourceError, match=r"'nosuchmic'.*input devices: 'mics_raw', 'mics'"):
        make_source(AlsaSourceConfig(device="nosuchmic"))


def test_stopped_device_is_detected_in_time_then_reopened(devices: Devices) -> None:
    from service.sources.alsa import DeviceLostError

    writer = FifoWriter(
        devices.fifo("mics"), _noise(3, 16000), chunk=1600, period_s=0.1, stall_after=8000
    )
    devices.start(mics=writer)
    config = AlsaSourceConfig(
        device="mics",
        block_size=160,
        stall_timeout_s=0.3,
        close_timeout_s=2.0,
        backoff_initial_s=0.05,
    )
    with make_source(config) as source:
        last_start = -1
        with pytest.raises(DeviceLostError, match=r"no audio for 0\.3 s"):
            while True:
                last_start = source.read().first_sample
        detected = time.monotonic()
        assert writer.stalled.is_set()
        # raised at once, not after closing the stream (close_timeout_s, 2 s, bounds that)
        assert detected - source.lost_at < 0.5
        after_frames = source.lost_at - source.last_progress
        after_writer = source.lost_at - writer.stalled_at
        print(
            f"stall detected {after_frames * 1e3:.0f} ms after the last frames arrived, "
            f"{after_writer * 1e3:.0f} ms after the last write (stall_timeout_s "
            f"{config.stall_timeout_s}, stream latency {source.stream_latency_s * 1e3:.0f} ms)"
        )
        assert config.stall_timeout_s <= after_frames < config.stall_timeout_s + 0.05
        assert after_writer < config.stall_timeout_s + source.stream_latency_s + 0.1
        assert source.stats.device_losses == 1
        writer.resume.set()  # the device comes back: the source reopens it by name
        block, deadline = None, time.monotonic() + 10
        while block is None and time.monotonic() < deadline:
            try:
                block = source.read()
            except DeviceLostError:
                continue
        assert block is not None, "device was not reopened"
        assert source.stats.reopens == 1
        assert block.first_sample > last_start


def test_without_reopen_a_lost_device_fails_for_good(devices: Devices) -> None:
    from service.sources.alsa import DeviceLostError

    writer = FifoWriter(
        devices.fifo("mics"), _noise(3, 16000), chunk=1600, period_s=0.1, stall_after=8000
    )
    devices.start(mics=writer)
    config = AlsaSourceConfig(device="mics", block_size=160, stall_timeout_s=0.3,
                              close_timeout_s=0.2, backoff_initial_s=0.05, reopen=False)
    with make_source(config) as source:
        with pytest.raises(DeviceLostError, match=r"no audio for 0\.3 s"):
            while True:
                source.read()
        writer.resume.set()  # the device would come back: it is not reopened
        with pytest.raises(SourceError, match=r"lost \(no audio for 0\.3 s\); source\.reopen"):
            source.read()
        assert source.stats.reopens == 0


def test_rescan_while_a_stream_closes_in_the_background_does_not_crash(devices: Devices) -> None:
    """close() hands the stream to a helper thread; rescanning at once used to free it under it.

    Before PortAudio calls were serialised this segfaulted the interpreter now and then (CI
    stop 9). Each round: open, read, close, rescan immediately, then open again.
    """
    from service.sources.alsa import rescan_devices

    devices.start(mics=FifoWriter(devices.fifo("mics"), _noise(4, 1600), chunk=160, period_s=0.01))
    config = AlsaSourceConfig(device="mics", block_size=160, close_timeout_s=0.01)
    for _ in range(8):
        source = make_source(config)
        source.read()
        source.close()  # returns at once; the close may still be running
        rescan_devices()  # waits for it instead of terminating PortAudio under it
    with make_source(config) as source:
        assert source.read().n_frames == 160

"""RingBuffer: wrap-around, ragged writes, allocation-free reads, monotonic counter."""

import numpy as np
import pytest

from service.dsp.ring_buffer import RingBuffer
from service.errors import ConfigError


def test_ragged_writes_read_back_latest_window() -> None:
    rng = np.random.default_rng(1)
    data = rng.standard_normal((5000, 2)).astype(np.float32)
    ring = RingBuffer(700)
    pos = 0
    while pos < data.shape[0]:
        n = int(rng.integers(0, 400))
        ring.write(data[pos : pos + n])
        pos = min(pos + n, data.shape[0])
        k = min(ring.available, 650)
        assert ring.total_written == pos
        np.testing.assert_array_equal(ring.latest(k), data[pos - k : pos])


def test_latest_into_out_reuses_the_array_across_the_wrap() -> None:
    ring = RingBuffer(8)
    out = np.empty((5, 2), dtype=np.float32)
    for i in range(20):
        ring.write(np.full((1, 2), i, dtype=np.float32))
        if ring.available >= 5:
            got = ring.latest(5, out=out)
            assert got is out
            np.testing.assert_array_equal(out[:, 0], np.arange(i - 4, i + 1))


def test_block_larger_than_capacity_keeps_its_tail() -> None:
    ring = RingBuffer(10)
    ring.write(np.zeros((3, 2), dtype=np.float32))
    block = np.arange(50, dtype=np.float32).reshape(25, 2)
    ring.write(block)
    assert ring.total_written == 28
    np.testing.assert_array_equal(ring.latest(10), block[-10:])


def test_write_zeros_advances_the_counter_with_silence() -> None:
    ring = RingBuffer(6)
    ring.write(np.ones((6, 2), dtype=np.float32))
    ring.write_zeros(4)
    assert ring.total_written == 10
    np.testing.assert_array_equal(ring.latest(6)[:, 0], [1, 1, 0, 0, 0, 0])


def test_misuse_raises_config_errors() -> None:
    ring = RingBuffer(4)
    with pytest.raises(ConfigError):
        ring.write(np.zeros((3, 3), dtype=np.float32))
    with pytest.raises(ConfigError):
        ring.latest(1)
    ring.write(np.zeros((2, 2), dtype=np.float32))
    with pytest.raises(ConfigError):
        ring.latest(2, out=np.zeros((2, 2)))
    with pytest.raises(ConfigError):
        RingBuffer(0)


def test_window_latest_is_the_windowed_latest_frame_bit_for_bit_across_wraps() -> None:
    rng = np.random.default_rng(3)
    ring = RingBuffer(100)
    window = rng.random(37).astype(np.float32)
    out = np.zeros((2, 37), dtype=np.float32)
    checked = 0
    for _ in range(60):
        ring.write(rng.standard_normal((int(rng.integers(1, 30)), 2)).astype(np.float32))
        if ring.available >= 37:
            got = ring.window_latest(window, out)
            assert got is out
            assert np.array_equal(out, np.multiply(ring.latest(37).T, window))
            checked += 1
    assert checked > 50
    with pytest.raises(ConfigError):
        ring.window_latest(window, np.zeros((2, 36), dtype=np.float32))
    with pytest.raises(ConfigError, match="window must be float32"):
        ring.window_latest(window.astype(np.float64), out)
    with pytest.raises(ConfigError):
        RingBuffer(100).window_latest(window, out)  # nothing written yet


def test_write_by_hops_stops_at_each_hop_end_whatever_the_block_sizes() -> None:
    data = np.arange(2 * 1000, dtype=np.float32).reshape(1000, 2)
    for blocks in ([1000], [7] * 142 + [6], [300, 1, 699]):
        ring, next_end, seen, pos = RingBuffer(512, 2), 256, [], 0
        for size in blocks:
            for end in ring.write_by_hops(data[pos : pos + size], size, next_end, 100):
                assert ring.total_written == end  # the window ending at ``end`` is in the ring
                np.testing.assert_array_equal(ring.latest(1)[0], data[end - 1])
                seen.append(end)
                next_end = end + 100
            pos += size
        assert seen == [256, 356, 456, 556, 656, 756, 856, 956], blocks
        assert ring.total_written == 1000
    ring = RingBuffer(512, 2)
    assert list(ring.write_by_hops(None, 300, 256, 100)) == [256]  # silence counts as well

"""The identification schedule in stream time drives the tracker's identification."""

from __future__ import annotations

import numpy as np
import pytest

from service.errors import ConfigError
from service.messages import AudioBlock
from service.tracking import TdoaConfig, TdoaTracker
from service.tracking.phases import IdentificationPhases

FS = 16000


def blocks(first_sample: int, n_blocks: int, size: int = 512):
    rng = np.random.default_rng(1)
    for k in range(n_blocks):
        start = first_sample + k * size
        yield AudioBlock(rng.normal(0, 0.1, (size, 2)).astype(np.float32), start, FS, 0.0)


def test_each_source_in_turn_then_all_from_the_first_sample_on() -> None:
    tracker = TdoaTracker(TdoaConfig(), 2, 0.2, FS)
    phases = IdentificationPhases(tracker, seconds_per_source=0.5)
    seen = []
    for block in blocks(first_sample=123_456, n_blocks=40):  # the stream need not start at 0
        seen.append(phases.advance(block))
        tracker.push(block)
    per_block = 512 / FS
    expected = [min(int(k * per_block / 0.5), 2) for k in range(40)]
    assert seen == [None if e == 2 else e for e in expected]
    assert phases.done and tracker.identity is not None


def test_bad_duration() -> None:
    with pytest.raises(ConfigError):
        IdentificationPhases(TdoaTracker(TdoaConfig(), 2, 0.2, FS), 0.0)

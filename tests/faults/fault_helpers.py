"""Helpers of the fault tests: rendered audio, a home, the ALSA harness (tests.helpers.alsa), the
daemon as a subprocess, and recorders that wait on conditions (never on sleeps)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from service.scene import DEFAULT_SCENE
from tests.helpers.alsa import FifoWriter
from tests.helpers.bad_inputs import write_home
from tests.helpers.recordings import IDENTIFY_S, render, room_config, write_wav

__all__ = [
    "IDENTIFY_S",
    "Recorder",
    "ResumingWriter",
    "render_start",
    "write_home",
    "write_wav",
]


def render_start(seconds: float) -> np.ndarray:
    """(n, 2) float32: the default room heard from the start pose, identification first."""
    return render(room_config(DEFAULT_SCENE.start.to_pose()), [], seconds)


def to_int16(samples: np.ndarray) -> np.ndarray:
    return np.clip(np.round(samples * 32767), -32768, 32767).astype("<i2")


class ResumingWriter(FifoWriter):
    """FifoWriter that, after its stall, goes on from where it stopped (FifoWriter restarts
    from the first frame whenever the reader reopens the FIFO, which would replay the
    identification audio to a pipeline that has finished identifying)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._pos = 0
        self.stall_time = 0.0

    def _feed(self, fh) -> None:
        pos = self._pos if self.resume.is_set() else 0
        while not self.stop.is_set():
            if (
                self.stall_after is not None
                and self._written >= self.stall_after
                and not self.resume.is_set()
            ):
                self._pos = pos
                self.stall_time = self.stalled_at  # the last write before the stall
                self.stalled.set()
                self.resume.wait()
            block = self.frames[pos : pos + self.chunk]
            fh.write(block.tobytes())
            fh.flush()
            self._written += block.shape[0]
            self.stalled_at = time.monotonic()
            pos = (pos + self.chunk) % self.frames.shape[0]
            self._pos = pos
            self.stop.wait(self.period_s)


class Recorder:
    """Thread-safe list of (time.monotonic(), item) with waiting on a predicate."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.items: list[tuple[float, Any]] = []

    def __call__(self, item: Any) -> None:
        with self._cond:
            self.items.append((time.monotonic(), item))
            self._cond.notify_all()

    def wait_for(
        self, predicate: Callable[[list[tuple[float, Any]]], bool], timeout: float
    ) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: predicate(self.items), timeout)

    def snapshot(self) -> list[tuple[float, Any]]:
        with self._cond:
            return list(self.items)

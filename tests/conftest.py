"""What every test folder shares: the compiled chain, built once before the first test, and
the ``devices`` fixture (real ALSA capture devices without hardware, ``tests.helpers.alsa``).

The front-end, tracker and control law compile with numba when they are built (once per
machine, then cached). Building the service's pipeline at the start of the session compiles
them outside any test's timeout, and a command run in a subprocess later says on a fresh
machine what it says on a warm one (no compile notice among the lines a test counts).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.helpers.alsa import Devices


def pytest_sessionstart(session: pytest.Session) -> None:
    from service.config import ServiceConfig
    from service.pipeline.build import build_front_end, build_pipeline
    from tests.helpers.recordings import SCENE_HOME

    config = ServiceConfig()
    build_pipeline(config, SCENE_HOME)
    build_front_end(config.tdoa.gcc, config.source.sample_rate, config.microphones.mic_pair())


@pytest.fixture
def devices(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Devices]:
    """ALSA capture devices fed from files under a temporary HOME; stopped after the test."""
    env = Devices(tmp_path, monkeypatch)
    yield env
    env.stop()

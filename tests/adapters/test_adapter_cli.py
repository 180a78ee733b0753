"""``aural-servo base --sim`` waiting for a router that is not there: Ctrl-C still stops it."""

from __future__ import annotations

import os
import signal

import pytest
from adapter_helpers import free_port, spawn_base, stop_process

pytestmark = pytest.mark.zenoh


def test_ctrl_c_stops_a_base_that_waits_for_its_router() -> None:
    base = spawn_base(free_port(), full_cli=True)  # nobody listens there
    try:
        first = base.stdout.readline()  # printed just before the session is opened
        assert first.startswith("sim base (holonomic): client"), first
        os.kill(base.pid, signal.SIGINT)
        base.wait(10.0)
    finally:
        stop_process(base)
    assert base.returncode == 130

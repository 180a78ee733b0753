"""``aural-servo base --sim`` waiting for a router that is not there: Ctrl-C still stops it."""

from __future__ import annotations

import os
import signal
import subprocess

import pytest
from adapter_helpers import free_port, spawn_base, stop_process

pytestmark = pytest.mark.zenoh


def test_ctrl_c_stops_a_base_that_waits_for_its_router() -> None:
    base = spawn_base(free_port(), full_cli=True)  # nobody listens there
    try:
        first = base.stdout.readline()  # printed just before the session is opened
        assert first.startswith("sim base (holonomic): client"), first
        os.kill(base.pid, signal.SIGINT)
        # well under the 30 s connect timeout, so a Ctrl-C ignored until then still fails; not
        # 10 s: once, as the first test of a fresh CI venv, the exit took longer
        base.wait(20.0)
    except subprocess.TimeoutExpired:
        out, err = stop_process(base)
        pytest.fail(f"the base ignored Ctrl-C for 20 s; stdout {out!r}, stderr {err[-2000:]!r}")
    finally:
        stop_process(base)
    assert base.returncode == 130

"""``aural-servo base --sim`` waiting for a router that is not there: Ctrl-C still stops it."""

from __future__ import annotations

import os
import signal
import subprocess

import pytest
from adapter_helpers import spawn_base, stop_process

from tests.helpers.net import free_port

pytestmark = pytest.mark.zenoh


@pytest.mark.parametrize("sigint_ignored", [False, True], ids=["foreground", "background-job"])
def test_ctrl_c_stops_a_base_that_waits_for_its_router(sigint_ignored: bool) -> None:
    # nobody listens there; a background job inherits SIGINT ignored, the command must still stop
    base = spawn_base(free_port(), full_cli=True, sigint_ignored=sigint_ignored)
    try:
        first = base.stdout.readline()  # printed just before the session is opened
        assert first.startswith("sim base (holonomic): client"), first
        os.kill(base.pid, signal.SIGINT)
        base.wait(10.0)  # well under the 30 s connect timeout
    except subprocess.TimeoutExpired:
        out, err = stop_process(base)
        pytest.fail(f"the base ignored Ctrl-C for 10 s; stdout {out!r}, stderr {err[-2000:]!r}")
    finally:
        stop_process(base)
    assert base.returncode == 130

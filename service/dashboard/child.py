"""The dashboard in a child process beside another command (``aural-servo demo --dashboard``):
its own interpreter, so the page's work never takes the service's GIL."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass

from service.errors import ConfigError

READY_PREFIX = "dashboard: "


@dataclass(frozen=True)
class RunningDashboard:
    """url: the page's address; pid: the child process (ours) serving it."""

    url: str
    pid: int


@contextlib.contextmanager
def dashboard_process(http: str, connect: str) -> Iterator[RunningDashboard]:
    """``aural-servo dashboard --http HTTP -e CONNECT`` running while the block runs; yields
    it once its page is served. Ended with SIGINT (then killed after 5 s)."""
    child = subprocess.Popen(
        [sys.executable, "-m", "service", "dashboard", "--http", http, "-e", connect],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None and child.stderr is not None
        line = child.stdout.readline()
        if not line.startswith(READY_PREFIX):
            child.wait(timeout=5)
            reason = (child.stderr.read().strip().splitlines() or ["it exited"])[-1]
            raise ConfigError(f"the dashboard did not start: {reason}")
        yield RunningDashboard(line.removeprefix(READY_PREFIX).strip(), child.pid)
    finally:
        if child.poll() is None:
            child.send_signal(signal.SIGINT)
            try:
                child.wait(timeout=5)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()

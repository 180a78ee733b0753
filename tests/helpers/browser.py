"""The dashboard's tests in a real browser: the page's counters, a dashboard process and its
URL (the fixture that opens headless Chromium is tests/dashboard/conftest.py)."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

from service.dashboard.child import READY_PREFIX


def page(driver: Any) -> dict[str, Any]:
    """What the page counts (``window.auralDashboard``), read in the page."""
    return driver.execute_script(
        "const D = window.auralDashboard, banner = document.getElementById('nodata');"
        " return {statuses: D.statuses, live: D.live, states: D.states.map((s) => s.state),"
        " tau_hz: D.tauRateHz(), status_hz: D.statusRateHz(), page_errors: D.pageErrors,"
        " reconnects: D.reconnects,"
        " bus: D.health && D.health.bus, banner: banner.textContent,"
        " banner_shown: getComputedStyle(banner).display !== 'none'}"
    )


def wait_page(driver: Any, ok: Callable[[dict[str, Any]], bool], timeout: float) -> dict:
    """Poll the page every 0.1 s until ``ok(page(driver))``; AssertionError after ``timeout``."""
    deadline = time.monotonic() + timeout
    seen = page(driver)
    while not ok(seen):
        assert time.monotonic() < deadline, f"the page did not get there in {timeout} s: {seen}"
        time.sleep(0.1)
        seen = page(driver)
    return seen


def console_errors(driver: Any) -> list[dict[str, Any]]:
    """The console entries at level SEVERE since the last call."""
    return [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]


def spawn(*args: str) -> subprocess.Popen[str]:
    """``python -m service ARGS`` with stdout piped (stderr to a file is the caller's choice)."""
    return subprocess.Popen(
        [sys.executable, "-m", "service", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )


def read_url(proc: subprocess.Popen[str]) -> str:
    """The URL a dashboard (or ``demo --dashboard``) prints once its page is served."""
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith(READY_PREFIX):
            return line.removeprefix(READY_PREFIX).strip()
    raise AssertionError(f"no dashboard URL (exit {proc.wait()})")


def stop(proc: subprocess.Popen[str], timeout: float = 10.0) -> None:
    """SIGINT (ours, by pid), then SIGKILL if it does not exit."""
    if proc.poll() is None:
        proc.send_signal(2)
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()

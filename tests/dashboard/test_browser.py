"""The dashboard in a real browser (headless Chromium): a simulated homing watched live, and the
page through a router killed and restarted under the service."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from service.bus import BusConfig, SessionMode, open_session
from tests.helpers.bad_inputs import noise, write_home
from tests.helpers.browser import console_errors, page, read_url, spawn, stop, wait_page
from tests.helpers.cli import spawn_daemon, stop_daemon
from tests.helpers.net import free_port
from tests.helpers.recordings import write_wav

pytestmark = [pytest.mark.zenoh, pytest.mark.timeout(90)]  # a hang guard: each takes 30-45 s

MIN_TAU_HZ = 10.0  # the τ charts' redraws with new data, measured in the page [1/s]
SCREENSHOT_ENV = "AURAL_SERVO_DASHBOARD_SCREENSHOT"  # where to keep the homing's screenshot


def first_in_order(states: list[str], wanted: list[str]) -> bool:
    """True when each of ``wanted`` occurs in ``states``, each after the one before."""
    at = 0
    for state in wanted:
        try:
            at = states.index(state, at) + 1
        except ValueError:
            return False
    return True


def test_homing_watched_live_in_the_browser(browser: Any, tmp_path: Path) -> None:
    started = time.monotonic()
    demo = spawn("demo", "--dashboard", "127.0.0.1:0", "--max-time", "40",
                 "--out", str(tmp_path))
    try:
        browser.get(read_url(demo))
        assert page(browser)["banner_shown"]  # before the first status: "no data"
        wait_page(browser, lambda p: "servoing" in p["states"], 40)
        servoing_at = time.monotonic()
        time.sleep(3.0)  # the page's rate window: 3 s of servoing
        servoing = page(browser)
        seen = wait_page(browser, lambda p: p["states"][-1:] == ["converged"], 30)
        converged_at = time.monotonic()
        browser.save_screenshot(os.environ.get(SCREENSHOT_ENV, str(tmp_path / "dashboard.png")))
        errors = console_errors(browser)
    finally:
        stop(demo)  # once converged: the demo's plot is not what is tested here
    print(f"page: servoing after {servoing_at - started:.1f} s, converged after "
          f"{converged_at - started:.1f} s; while servoing: tau charts "
          f"{servoing['tau_hz']:.1f} Hz, statuses {servoing['status_hz']:.1f} Hz; "
          f"states {seen['states']}")
    assert first_in_order(seen["states"], ["identifying", "servoing", "converged"]), seen
    assert servoing["tau_hz"] >= MIN_TAU_HZ, servoing
    assert servoing["live"] and not servoing["banner_shown"], servoing
    assert not errors, errors
    assert seen["page_errors"] == 0, seen


def test_router_killed_and_restarted_the_page_goes_no_data_then_live(
    browser: Any, tmp_path: Path
) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    wav = write_wav(tmp_path / "noise.wav", noise(40.0))
    config = tmp_path / "daemon.toml"
    config.write_text(
        f'n_sources = 3\n[source]\ntype = "wav"\npath = "{wav}"\nrealtime = true\n'
        f'block_size = 512\n[bus]\nmode = "client"\nlisten = []\nconnect = ["{endpoint}"]\n'
    )
    home = write_home(tmp_path / "home.json")

    router = subprocess.Popen([sys.executable, "-m", "service", "router", "-l", endpoint],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    daemon = spawn_daemon(config, home, tmp_path / "daemon.log")
    dashboard = spawn("dashboard", "--http", "127.0.0.1:0", "-e", endpoint)
    try:
        browser.get(read_url(dashboard))
        live = wait_page(browser, lambda p: p["live"] and p["statuses"] > 20, 40)
        os.kill(router.pid, signal.SIGKILL)  # ours, by pid
        router.wait(5)
        killed = time.monotonic()
        down = wait_page(browser, lambda p: not p["live"] and p["banner_shown"], 5)
        silent_s = time.monotonic() - killed
        # the new router on the same port, in this process (no interpreter to start)
        with open_session(BusConfig(mode=SessionMode.ROUTER, listen=(endpoint,), connect=())):
            restarted = time.monotonic()
            back = wait_page(browser, lambda p: p["live"] and p["statuses"] > down["statuses"],
                             30)
            resumed_s = time.monotonic() - restarted
            gaps = browser.execute_script("return window.auralDashboard.gaps")
    finally:
        stop(dashboard)
        stop_daemon(daemon)
        if router.poll() is None:
            router.kill()
            router.wait()
    print(f"router killed: 'no data' after {silent_s:.1f} s; live again {resumed_s:.1f} s "
          "after the restart")
    assert live["statuses"] <= down["statuses"] < back["statuses"]
    assert gaps >= 1  # the τ lines break at the silence, never bridge it as if live
    assert down["banner"].startswith("no data")
    assert silent_s <= 2.0  # "no data" after 1 s of silence (polled every 0.1 s)

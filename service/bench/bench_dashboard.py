"""``aural-servo bench dashboard``: what an open dashboard costs the service, and its memory.

Latency: ``bench daemon``'s hop -> twist latency (a recording of the room paced at real time,
the runner publishing every twist and, as the daemon does, a status at every tick) twice in
one run: without a dashboard, then with ``aural-servo dashboard`` (its own process, a client of
the same router) and ``--browsers`` headless Chromium pages open on it; printed side by side.
Soak (``--soak-seconds``; 0: none): the same service for that long with the dashboard and one
page open; the dashboard process's RSS and the page's JS heap (``performance.memory``) are
sampled every ``--sample-seconds``: after the first minute, at the end, the largest, and the
slope fitted over the run. Chromium, its driver and selenium: see service.dashboard.browser.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from service.cli.common import positive_float, seconds_at_least
from service.errors import ConfigError

MB = 1024.0 * 1024.0
SOAK_WARM_UP_S = 60.0  # memory is compared from this far into the soak (caches, JIT) [s]
HEAP_SCRIPT = "return performance.memory.usedJSHeapSize"


def rss_of(pid: int) -> int:
    """Resident set size of process ``pid`` [bytes] (Linux /proc)."""
    with open(f"/proc/{pid}/statm") as handle:
        return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


@dataclass
class MemorySamples:
    """(time since the start [s], dashboard RSS [bytes], page JS heap [bytes]) per sample."""

    rows: list[tuple[float, int, int]] = field(default_factory=list)

    def line(self, column: int, name: str) -> str:
        t = np.array([r[0] for r in self.rows])
        v = np.array([r[column] for r in self.rows], dtype=float) / MB
        warm = t >= min(SOAK_WARM_UP_S, t[-1])
        first = float(v[warm][0])
        slope = float(np.polyfit(t[warm], v[warm], 1)[0]) * 60.0 if warm.sum() > 1 else 0.0
        return (f"{name} {first:.1f} MB at {t[warm][0]:.0f} s -> {v[-1]:.1f} MB at "
                f"{t[-1]:.0f} s (max {v.max():.1f} MB, fitted slope {slope:+.3f} MB/min)")


@contextlib.contextmanager
def pages(url: str, count: int) -> Iterator[list[Any]]:
    """``count`` headless Chromium pages open on ``url`` while the block runs."""
    from service.dashboard.browser import headless_chromium

    with contextlib.ExitStack() as stack:
        drivers = []
        for _ in range(count):
            driver = headless_chromium()
            stack.callback(driver.quit)
            driver.get(url)
            drivers.append(driver)
        yield drivers


def statuses_seen(drivers: list[Any]) -> list[int]:
    """The live statuses each page received (its own count, read in the page)."""
    return [d.execute_script("return window.auralDashboard.statuses") for d in drivers]


def _sample(pid: int, driver: Any, stop: threading.Event, period_s: float,
            out: MemorySamples) -> None:
    started = time.monotonic()
    while True:
        out.rows.append((time.monotonic() - started, rss_of(pid), driver.execute_script(
            HEAP_SCRIPT)))
        if stop.wait(period_s):
            return


def main(seconds: float, browsers: int, soak_s: float, sample_s: float) -> None:
    from service.bench.bench_daemon import _config, _free_port, _spread, measure_latency
    from service.dashboard.browser import chromium_missing
    from service.dashboard.child import dashboard_process
    from service.demo import teach_in_room
    from service.scene import DEFAULT_SCENE

    if browsers < 1:
        raise ConfigError(f"--browsers must be at least 1, got {browsers}")
    missing = chromium_missing()
    if missing:
        raise ConfigError(f"bench dashboard opens real browsers: {missing}")
    home = teach_in_room(_config(_free_port(), realtime=False), DEFAULT_SCENE.home.to_pose())
    memory = MemorySamples()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        alone, _ = measure_latency(seconds, folder, home, status=True)
        port = _free_port()
        with dashboard_process("127.0.0.1:0", f"tcp/127.0.0.1:{port}") as dashboard, \
                pages(dashboard.url, browsers) as drivers:
            watched, _ = measure_latency(seconds, folder, home, port=port, status=True)
            seen = statuses_seen(drivers)
        if soak_s > 0:  # a dashboard and a page of its own
            port = _free_port()
            with dashboard_process("127.0.0.1:0", f"tcp/127.0.0.1:{port}") as dashboard, \
                    pages(dashboard.url, 1) as (page,):
                stop = threading.Event()
                sampler = threading.Thread(
                    target=_sample, args=(dashboard.pid, page, stop, sample_s, memory)
                )
                sampler.start()
                try:
                    soak, _ = measure_latency(soak_s, folder, home, port=port, status=True)
                finally:
                    stop.set()
                    sampler.join()
    print("hop -> twist received on <ns>/cmd_vel over Zenoh loopback, a status at every tick:")
    print(f"  no dashboard:                          {_spread(alone.received)} "
          f"({len(alone.received)} hops, {alone.lost} twists lost)")
    print(f"  dashboard + {browsers} browser page(s) open:     {_spread(watched.received)} "
          f"({len(watched.received)} hops, {watched.lost} twists lost; statuses received by "
          f"the pages: {', '.join(map(str, seen))})")
    if memory.rows:
        print(f"soak {soak_s:.0f} s, dashboard + 1 page open (hop -> twist "
              f"{_spread(soak.received)}):")
        print(f"  {memory.line(1, 'dashboard process RSS')}")
        print(f"  {memory.line(2, 'page JS heap (used)')}")


def register(benches: argparse._SubParsersAction) -> None:
    parser = benches.add_parser(
        "dashboard", help="twist latency with and without dashboard pages open; its memory"
    )
    parser.add_argument("--seconds", type=seconds_at_least(1.0), default=20.0,
                        help="each latency run's length [s], at least 1")
    parser.add_argument("--browsers", type=int, default=3,
                        help="headless Chromium pages open in the second run (default 3)")
    parser.add_argument("--soak-seconds", type=float, default=0.0,
                        help="then this long with the dashboard and one page open, memory "
                        "sampled (0: no soak; the figures in the docs: 600) [s]")
    parser.add_argument("--sample-seconds", type=positive_float, default=10.0,
                        help="memory sampling period of the soak [s]")
    parser.set_defaults(
        handler=lambda a: main(a.seconds, a.browsers, a.soak_seconds, a.sample_seconds) or 0
    )

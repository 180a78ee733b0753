"""``aural-servo bench dashboard``: what an open dashboard costs the service, and its memory.

Latency: ``bench daemon``'s hop -> twist latency (a recording of the room paced at real time,
the runner publishing every twist and, as the daemon does, a status at every tick) four times
in one run, printed side by side: without a dashboard; with ``aural-servo dashboard`` (its own
process, a client of the same router) and no page; with ``--browsers`` headless Chromium pages
open on it at the service's priority; and with them at nice BROWSER_NICE (a laptop's browser,
which does not take the robot's CPU). Chromium is kept from raising its own priority, as a
user's browser is (service.dashboard.browser). Each run also prints the CPU each process used
over its last ``--seconds`` (CpuWatch) and what each page received and drew.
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
from typing import TYPE_CHECKING, Any

import numpy as np

from service.cli.common import positive_float, seconds_at_least
from service.errors import ConfigError

if TYPE_CHECKING:  # the service's modules are loaded when the bench runs, not at CLI start
    from service.bench.bench_daemon import Latencies

MB = 1024.0 * 1024.0
SOAK_WARM_UP_S = 60.0  # memory is compared from this far into the soak (caches, JIT) [s]
HEAP_SCRIPT = "return performance.memory.usedJSHeapSize"
PAGE_SCRIPT = "const D = window.auralDashboard; return [D.statuses, D.batches, D.tauDrawCount]"
PAGE_COUNTS = ("statuses", "batches", "redraws")  # PAGE_SCRIPT's
CPU_SAMPLE_S = 0.5  # CPU times read this often, the window's start picked among them [s]
BROWSER_NICE = 19  # the pages of the last run: a laptop's browser, not the robot's CPU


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


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far [s] (Linux /proc); 0 once it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as handle:
            fields = handle.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def host_cpu_seconds() -> float:
    """CPU time spent by every process of the host so far, all cores [s] (/proc/stat)."""
    with open("/proc/stat") as handle:
        ticks = handle.readline().split()[1:]
    busy = sum(int(v) for v in ticks[:8]) - int(ticks[3]) - int(ticks[4])  # not idle, iowait
    return busy / os.sysconf("SC_CLK_TCK")


def descendants(pid: int) -> list[int]:
    """The processes under ``pid`` (children, their children, ...), from /proc."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as handle:
                    parent = int(handle.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
            children.setdefault(parent, []).append(int(entry))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def chromium_role(pid: int) -> str:
    """'renderer', 'GPU' or 'browser' (the browser process, its utilities, zygotes and the
    driver) of a Chromium process, from its command line."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as handle:
            line = handle.read()  # Chromium rewrites it: one string, spaces between
    except OSError:
        return "browser"
    kinds = {b"--type=renderer": "renderer", b"--type=gpu-process": "GPU"}
    return next((role for flag, role in kinds.items() if flag in line), "browser")


class CpuWatch:
    """CPU time per group of processes over the last ``last_s`` of a block [s]: ``service``
    (this process: the runner, the router, the twist listener), ``dashboard server``, and the
    Chromium processes of ``drivers`` by role; ``host`` (every process, all cores) says how
    busy the machine was besides; and what each page counted (PAGE_COUNTS: statuses
    received, the events that brought them, τ chart redraws). Sampled every CPU_SAMPLE_S in
    a thread; a process started in the window counts from 0."""

    def __init__(self, dashboard_pid: int | None, drivers: list[Any], last_s: float) -> None:
        self._dashboard = dashboard_pid
        self._drivers = drivers
        self._last_s = last_s
        self.seconds: dict[str, float] = {}
        self.page_counts: list[list[float]] = []  # per page: PAGE_COUNTS over the window
        self.wall_s = 0.0

    def _groups(self) -> dict[str, list[int]]:
        groups: dict[str, list[int]] = {"service": [os.getpid()]}
        if self._dashboard is not None:
            groups["dashboard server"] = [self._dashboard]
        for driver in self._drivers:
            root = driver.service.process.pid
            for pid in [root, *descendants(root)]:
                groups.setdefault(f"chromium {chromium_role(pid)}", []).append(pid)
        return groups

    def _snapshot(self) -> tuple[float, dict[tuple[str, int], float]]:
        groups = self._groups()  # walks /proc: slow on a busy host, before the clock is read
        now, host = time.monotonic(), host_cpu_seconds()
        used = {(name, pid): cpu_seconds(pid) for name, pids in groups.items() for pid in pids}
        used[("host", 0)] = host
        for i, driver in enumerate(self._drivers):
            for name, count in zip(PAGE_COUNTS, driver.execute_script(PAGE_SCRIPT),
                                   strict=True):
                used[(f"page {name}", i)] = count
        return now, used

    @contextlib.contextmanager
    def watching(self) -> Iterator[CpuWatch]:
        samples = [self._snapshot()]
        stop = threading.Event()

        def sample() -> None:
            while not stop.wait(CPU_SAMPLE_S):
                samples.append(self._snapshot())

        sampler = threading.Thread(target=sample, name="cpu-watch", daemon=True)
        sampler.start()
        try:
            yield self
        finally:
            stop.set()
            sampler.join()
        end_t, after = self._snapshot()
        start_t, before = min(samples, key=lambda s: abs(s[0] - (end_t - self._last_s)))
        self.wall_s = end_t - start_t
        for key, used in after.items():
            if key[0].startswith("page"):
                continue
            self.seconds[key[0]] = self.seconds.get(key[0], 0.0) + used - before.get(key, 0.0)
        self.page_counts = [
            [after[(f"page {name}", i)] - before.get((f"page {name}", i), 0.0)
             for name in PAGE_COUNTS]
            for i in range(len(self._drivers))
        ]

    def line(self) -> str:
        """Each group's share of one core over the window [%], the host's last."""
        return ", ".join(f"{name} {100 * used / self.wall_s:.0f} %"
                         for name, used in self.seconds.items())

    def pages_line(self) -> str:
        """What each page received and drew over the window, per second [1/s]."""
        return "; ".join(f"{n / self.wall_s:.1f} statuses/s in {b / self.wall_s:.1f} "
                         f"events/s, τ redrawn {d / self.wall_s:.1f} Hz"
                         for n, b, d in self.page_counts)


@contextlib.contextmanager
def pages(url: str, count: int, nice: int = 0) -> Iterator[list[Any]]:
    """``count`` headless Chromium pages open on ``url`` while the block runs, each its own
    browser, at niceness ``nice`` and unable to raise its priority."""
    from service.dashboard.browser import headless_chromium

    with contextlib.ExitStack() as stack:
        drivers = []
        for _ in range(count):
            driver = headless_chromium(nice=nice)
            stack.callback(driver.quit)
            driver.get(url)
            drivers.append(driver)
        yield drivers


def _sample(pid: int, driver: Any, stop: threading.Event, period_s: float,
            out: MemorySamples) -> None:
    started = time.monotonic()
    while True:
        out.rows.append((time.monotonic() - started, rss_of(pid), driver.execute_script(
            HEAP_SCRIPT)))
        if stop.wait(period_s):
            return


@dataclass
class Run:
    """One latency run: its label, the latencies, the CPU per process and what the pages saw."""

    label: str
    latencies: Latencies
    cpu: CpuWatch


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
    runs: list[Run] = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        with (cpu := CpuWatch(None, [], seconds)).watching():
            alone, _ = measure_latency(seconds, folder, home, status=True)
        runs.append(Run("no dashboard", alone, cpu))
        for label, count, nice in (
            ("dashboard server, no page", 0, 0),
            (f"dashboard + {browsers} pages, same priority", browsers, 0),
            (f"dashboard + {browsers} pages at nice {BROWSER_NICE}", browsers, BROWSER_NICE),
        ):
            port = _free_port()
            with dashboard_process("127.0.0.1:0", f"tcp/127.0.0.1:{port}") as dashboard, \
                    pages(dashboard.url, count, nice) as drivers:
                with (cpu := CpuWatch(dashboard.pid, drivers, seconds)).watching():
                    watched, _ = measure_latency(seconds, folder, home, port=port, status=True)
                runs.append(Run(label, watched, cpu))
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
    print("hop -> twist received on <ns>/cmd_vel over Zenoh loopback, a status at every tick;")
    print("CPU per process over each run [% of one core; host: every process, all cores]:")
    for run in runs:
        received = run.latencies.received
        print(f"  {run.label + ':':<40} {_spread(received)} ({len(received)} hops, "
              f"{run.latencies.lost} twists lost)")
        print(f"      CPU: {run.cpu.line()}")
        if run.cpu.page_counts:
            print(f"      pages: {run.cpu.pages_line()}")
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
                        help="headless Chromium pages in the third and fourth runs (default 3)")
    parser.add_argument("--soak-seconds", type=float, default=0.0,
                        help="then this long with the dashboard and one page open, memory "
                        "sampled (0: no soak; the figures in the docs: 600) [s]")
    parser.add_argument("--sample-seconds", type=positive_float, default=10.0,
                        help="memory sampling period of the soak [s]")
    parser.set_defaults(
        handler=lambda a: main(a.seconds, a.browsers, a.soak_seconds, a.sample_seconds) or 0
    )

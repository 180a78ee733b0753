"""SIGINT and SIGTERM stop every bus command promptly whatever its router did: ``run`` (a
simulated room, a client of ``aural-servo router``), ``base --sim`` and ``listen`` are real
processes on 127.0.0.1; the router is killed (SIGKILL), stopped (SIGTERM) or frozen (SIGSTOP)
while they serve, and the signal comes at once or seconds later; or it comes while the client
still waits for a router that never started. Each must exit within STOP_LIMIT_S, without a
traceback (``demo``: tests/pipeline/test_demo_ctrl_c.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from service.config_example import example_toml
from tests.helpers.bad_inputs import write_home
from tests.helpers.net import endpoint, free_port

pytestmark = [pytest.mark.zenoh, pytest.mark.timeout(240)]

STOP_LIMIT_S = 5.0  # signal -> exit, on a loaded 2-core host [s]
SERVE_LIMIT_S = 150.0  # start-up (imports, the room) on that host [s]


def spawn(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    """``python -m service ARGS``, stdout and stderr in ``log`` (read by ``wait_for_text``)."""
    with log.open("wb") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "service", *args],
            stdout=out,
            stderr=subprocess.STDOUT,
            # SIGABRT dumps its Python stacks; progress lines come as they are printed
            env={**os.environ, "PYTHONFAULTHANDLER": "1", "PYTHONUNBUFFERED": "1"},
        )


def wait_for_text(proc: subprocess.Popen[bytes], log: Path, text: str, timeout: float) -> None:
    """Until ``text`` appears in ``log``; fails if ``proc`` exits or ``timeout`` [s] passes."""
    deadline = time.monotonic() + timeout
    while text not in log.read_text(errors="replace"):
        assert proc.poll() is None, f"exited {proc.returncode}:\n{log.read_text()[-3000:]}"
        assert time.monotonic() < deadline, f"no {text!r} in {timeout} s:\n{log.read_text()}"
        time.sleep(0.2)


@contextmanager
def reaped(proc: subprocess.Popen[bytes]) -> Iterator[subprocess.Popen[bytes]]:
    """``proc``, killed (by its pid) if the test leaves it running."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()


def stop_time(proc: subprocess.Popen[bytes], signum: int) -> float:
    """Seconds from ``signum`` to the exit of ``proc`` (inf: still running after 4x the limit,
    then killed with its Python stacks in its log: faulthandler on SIGABRT)."""
    sent = time.monotonic()
    proc.send_signal(signum)
    try:
        proc.wait(4 * STOP_LIMIT_S)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        proc.wait()
        return float("inf")
    return time.monotonic() - sent


def check_clean_exit(
    proc: subprocess.Popen[bytes], log: Path, took_s: float, codes: tuple[int, ...]
) -> None:
    """``proc`` ended within STOP_LIMIT_S with one of ``codes`` and no traceback in ``log``."""
    text = log.read_text(errors="replace")
    assert took_s <= STOP_LIMIT_S, f"exit took {took_s:.1f} s:\n{text[-4000:]}"
    assert proc.returncode in codes, f"exit code {proc.returncode}:\n{text[-3000:]}"
    assert "Traceback" not in text, text[-4000:]


@pytest.fixture
def sim_run(tmp_path: Path) -> tuple[int, list[str]]:
    """(args of ``run`` on a simulated room, client of the router on PORT) for a free PORT."""
    port = free_port()
    config = tmp_path / "sim.toml"
    config.write_text(example_toml("sim").replace(endpoint(7447), endpoint(port)))
    home = write_home(tmp_path / "home.json")
    args = ["run", "--config", str(config), "--home", str(home), "--plain-logs"]
    return port, args


ROUTER_GONE = [
    # (how the router goes, seconds from its exit to the daemon's signal, the daemon's signal)
    pytest.param(signal.SIGKILL, 0.0, signal.SIGINT, id="router-killed-then-sigint"),
    pytest.param(signal.SIGTERM, 3.0, signal.SIGTERM, id="router-stopped-sigterm-3s-later"),
    # frozen: it holds the link open and no longer answers (a router going away on a loaded
    # host); Zenoh's own close then waited 10 s and raised
    pytest.param(signal.SIGSTOP, 1.0, signal.SIGINT, id="router-frozen-then-sigint"),
]


def router_goes(router: subprocess.Popen[bytes], signum: int) -> None:
    """Send ``signum`` to the router and wait for its exit (a frozen router stays, until
    ``reaped`` kills it)."""
    router.send_signal(signum)
    if signum != signal.SIGSTOP:
        router.wait(30)


@pytest.mark.slow
@pytest.mark.parametrize(("router_signal", "delay_s", "daemon_signal"), ROUTER_GONE)
def test_run_stops_on_a_signal_after_its_router_went_away(
    tmp_path: Path, sim_run, router_signal: int, delay_s: float, daemon_signal: int
) -> None:
    port, args = sim_run
    router_log, run_log = tmp_path / "router.log", tmp_path / "run.log"
    with (
        reaped(spawn(["router", "--listen", endpoint(port)], router_log)) as router,
        reaped(spawn(args, run_log)) as daemon,
    ):
        wait_for_text(daemon, run_log, "serving", SERVE_LIMIT_S)
        wait_for_text(daemon, run_log, "metrics", SERVE_LIMIT_S)  # it published a while
        router_goes(router, router_signal)
        time.sleep(delay_s)  # the moment of the signal is what is tested
        took = stop_time(daemon, daemon_signal)
    print(f"run: {signal.Signals(daemon_signal).name} -> exit in {took:.2f} s")
    check_clean_exit(daemon, run_log, took, (0,))
    assert "INFO stopped reason=stopped" in run_log.read_text()


@pytest.mark.slow
@pytest.mark.parametrize("daemon_signal", [signal.SIGINT, signal.SIGTERM])
def test_run_stops_on_a_signal_while_it_waits_for_its_router(
    tmp_path: Path, sim_run, daemon_signal: int
) -> None:
    _, args = sim_run  # nothing listens on the port
    run_log = tmp_path / "run.log"
    with reaped(spawn(args, run_log)) as daemon:
        wait_for_text(daemon, run_log, "waiting for the Zenoh router", SERVE_LIMIT_S)
        took = stop_time(daemon, daemon_signal)
    print(f"run: {signal.Signals(daemon_signal).name} while connecting -> exit in {took:.2f} s")
    check_clean_exit(daemon, run_log, took, (130, -signal.SIGTERM))


COMMANDS = [
    pytest.param(["base", "--sim", "--print-every", "0"], "sim base up", id="base"),
    pytest.param(["listen"], "", id="listen"),
]


@pytest.mark.slow
@pytest.mark.parametrize(("command", "ready"), COMMANDS)
@pytest.mark.parametrize("router_signal", [signal.SIGKILL, signal.SIGSTOP])
def test_bus_commands_stop_on_sigint_after_their_router_went_away(
    tmp_path: Path, command: list[str], ready: str, router_signal: int
) -> None:
    port = free_port()
    router_log, log = tmp_path / "router.log", tmp_path / "command.log"
    args = [*command, "--connect", endpoint(port)]
    with (
        reaped(spawn(["router", "--listen", endpoint(port)], router_log)) as router,
        reaped(spawn(args, log)) as proc,
    ):
        wait_for_text(router, router_log, "listening on", SERVE_LIMIT_S)
        if ready:
            wait_for_text(proc, log, ready, SERVE_LIMIT_S)
        time.sleep(2.0)  # connected and serving
        assert proc.poll() is None, log.read_text()
        router_goes(router, router_signal)
        took = stop_time(proc, signal.SIGINT)
    print(f"{command[0]}: SIGINT -> exit in {took:.2f} s")
    check_clean_exit(proc, log, took, (0,))



UNCLOSED_SESSION = """
import sys, zenoh
from service.bus import BusConfig, SessionMode
from service.bus.session import build_zenoh_config
from service.cli import exit_now
session = zenoh.open(build_zenoh_config(BusConfig(mode=SessionMode.PEER, listen=(), connect=())))
session.declare_subscriber("robot/**", lambda sample: None)  # a Zenoh callback thread
exit_now(3)
"""


def test_the_cli_exits_although_a_session_could_not_close() -> None:
    """A session left open (its close failed: the router went away) keeps Zenoh's callback
    thread, a non-daemon thread that the interpreter's exit waits for, for ever; the command
    line's exit gives it EXIT_JOIN_S and goes."""
    started = time.monotonic()
    done = subprocess.run([sys.executable, "-c", UNCLOSED_SESSION],
                          capture_output=True, text=True, timeout=60)
    took = time.monotonic() - started
    assert done.returncode == 3, done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    assert took < 20.0, f"{took:.1f} s"  # imports included, on a loaded host


@pytest.mark.slow
def test_base_stops_on_sigint_when_its_frozen_router_is_timed_out(tmp_path: Path, sim_run) -> None:
    """The daemon drives the base, the router freezes; SIGINT comes to the base as its lease
    of the router (10 s) runs out: Zenoh's close of its session waited 10 s here."""
    port, args = sim_run
    logs = {name: tmp_path / f"{name}.log" for name in ("router", "base", "run")}
    base_args = ["base", "--sim", "--print-every", "0", "--connect", endpoint(port)]
    with (
        reaped(spawn(["router", "--listen", endpoint(port)], logs["router"])) as router,
        reaped(spawn(base_args, logs["base"])) as base,
        reaped(spawn(args, logs["run"])) as daemon,
    ):
        wait_for_text(daemon, logs["run"], "metrics", SERVE_LIMIT_S)  # it drives the base
        router_goes(router, signal.SIGSTOP)
        time.sleep(1.0)
        check_clean_exit(daemon, logs["run"], stop_time(daemon, signal.SIGINT), (0,))
        time.sleep(6.0)  # the moment under test: the lease runs out during the close
        took = stop_time(base, signal.SIGINT)
    print(f"base: SIGINT 7 s after its router froze -> exit in {took:.2f} s")
    check_clean_exit(base, logs["base"], took, (0,))

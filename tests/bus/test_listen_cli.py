"""``aural-servo listen`` and ``aural-servo base`` as a newcomer runs them: a readable number of
lines a second by default, every sample with ``--all``, and ``--duration`` bounding the wait for
a router that is not there."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest

from service.bus import BusConfig, SessionMode, TwistPublisher, open_session
from service.cli.cmd_listen import MAX_LINES_PER_S
from service.messages import Twist2D
from tests.helpers.net import endpoint, free_port

pytestmark = pytest.mark.zenoh

SAMPLES = 300  # twists published at ~200 Hz, as fast as a daemon and a base together


class LineReader:
    """Reads a pipe in a thread, keeping (arrival time [s, monotonic], line) pairs."""

    def __init__(self, pipe) -> None:
        self._cond = threading.Condition()
        self.lines: list[tuple[float, str]] = []
        self._thread = threading.Thread(target=self._read, args=(pipe,), daemon=True)
        self._thread.start()

    def _read(self, pipe) -> None:
        for line in pipe:
            with self._cond:
                self.lines.append((time.monotonic(), line.rstrip("\n")))
                self._cond.notify_all()

    def wait_for(self, text: str, timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: any(text in s for _, s in self.lines), timeout)


def _listen_to_burst(*extra: str) -> list[tuple[float, str]]:
    """Publish SAMPLES twists (vx = i / 10000 m/s) at ~200 Hz from a peer that ``listen``, a
    peer connected to it alone (nothing else on the machine reaches it), hears; wait for the
    last one to be printed and return the twist lines with their arrival times."""
    port = free_port()
    conf = BusConfig(mode=SessionMode.PEER, listen=(endpoint(port),), connect=())
    with open_session(conf) as session, TwistPublisher(session, conf) as twists:
        listener = subprocess.Popen(
            [sys.executable, "-m", "service", "listen", "--mode", "peer", "--connect",
             endpoint(port), "--key", "robot/cmd_vel", "--duration", "60", *extra],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        try:
            out = LineReader(listener.stdout)
            assert twists.wait_for_matching(30.0)
            for i in range(1, SAMPLES + 1):
                twists.publish(Twist2D(i / 10000, 0.0, 0.0))
                time.sleep(0.005)  # the publisher's pace, not a wait for anything
            assert out.wait_for(f"vx={SAMPLES / 10000:+.4f}", 10.0), out.lines[-3:]
        finally:
            listener.terminate()
            listener.communicate(timeout=20)
    return [(t, line) for t, line in out.lines if "robot/cmd_vel: Twist" in line]


def _sample_number(line: str) -> int:
    return round(float(line.split("vx=")[1].split()[0]) * 10000)


def test_listen_prints_at_most_ten_lines_a_second_with_the_latest_values() -> None:
    lines = _listen_to_burst()
    span_s = lines[-1][0] - lines[0][0]
    assert len(lines) <= MAX_LINES_PER_S * span_s + 3, (len(lines), span_s)  # read-side jitter
    values = [_sample_number(line) for _, line in lines]
    assert values == sorted(values) and values[-1] == SAMPLES  # always the newest, never stale


def test_listen_all_prints_every_sample_in_order() -> None:
    lines = _listen_to_burst("--all")
    values = [_sample_number(line) for _, line in lines]
    # twists go out with congestion control DROP (a command must never stall its sender), so
    # on a loaded host the publisher itself may drop a few; the default mode would print
    # about 20 of these 300 (10 lines/s over the 1.5 s burst)
    assert values == sorted(set(values)) and values[-1] == SAMPLES, values
    assert len(values) >= 0.95 * SAMPLES, len(values)


@pytest.mark.parametrize("command", ["listen", "base"])
def test_duration_bounds_the_wait_for_a_router_that_is_not_there(command: str) -> None:
    # nobody listens on the port; without a bound the client would wait for ever
    args = [command, "--sim"] if command == "base" else [command]
    proc = subprocess.Popen(
        [sys.executable, "-m", "service", *args, "-e", endpoint(free_port()), "--duration", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert f"aural-servo {command}: error: cannot open the Zenoh session" in err

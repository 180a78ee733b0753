"""SIGINT and SIGTERM stop a command even when they land while its main thread holds the stop
event's lock (inside ``Event.wait``), where a handler calling ``Event.set`` waits for ever."""

from __future__ import annotations

import subprocess
import sys

import pytest

CHILD = """
import os, signal, sys, threading
from service.cli.common import signals_set, stop_on_signals

if sys.argv[1] == "daemon":
    stop = stop_on_signals()
    block = None
else:
    stop = threading.Event()
    block = signals_set(stop)
    block.__enter__()
# what Event.wait holds at the instant it takes its lock back: the handler runs in there
with stop._cond:
    os.kill(os.getpid(), signal.SIGINT)
    sum(range(1000))  # a few bytecodes: the handler runs before the lock is released
print("set" if stop.wait(10) else "not set", flush=True)
if block is not None:
    block.__exit__(None, None, None)
"""


@pytest.mark.parametrize("kind", ["daemon", "block"])
def test_a_signal_inside_the_stop_events_lock_still_stops(kind: str) -> None:
    done = subprocess.run([sys.executable, "-c", CHILD, kind], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "set"


def test_leaving_the_block_neither_sets_the_event_nor_keeps_its_thread() -> None:
    import threading

    from service.cli.common import signals_set

    stop = threading.Event()
    with signals_set(stop):
        pass
    for thread in threading.enumerate():
        if thread.name == "aural-signals":
            thread.join(2.0)
    assert not stop.is_set()
    assert "aural-signals" not in [t.name for t in threading.enumerate()]

"""Helpers of the adapter tests: the base as a subprocess, a base-state watcher."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from typing import Any

import zenoh

from service.bus import codec
from tests.helpers.net import endpoint

State = dict[str, Any]


# `aural-servo base` with only its own sub-command registered: the same parser and handler,
# without importing every other command (the full CLI takes seconds to start on a busy machine).
_BASE_ONLY = """
import sys
from service.cli import OneLineArgumentParser, cmd_base
parser = OneLineArgumentParser(prog="aural-servo")
cmd_base.register(parser.add_subparsers(parser_class=OneLineArgumentParser))
args = parser.parse_args(sys.argv[1:])
sys.exit(args.handler(args))
"""


def spawn_base(
    port: int, *extra: str, full_cli: bool = False, sigint_ignored: bool = False
) -> subprocess.Popen[str]:
    """``aural-servo base --sim`` as a client of the router on ``port``; ``full_cli``: through
    ``python -m service`` exactly as a user runs it; ``sigint_ignored``: started with SIGINT
    ignored, as a shell's background job is."""
    launcher = ["-m", "service"] if full_cli else ["-c", _BASE_ONLY]
    options = ["--sim", "--print-every", "0", "-e", endpoint(port), "--connect-timeout", "30"]
    return subprocess.Popen(
        [sys.executable, *launcher, "base", *options, *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_ignore_sigint if sigint_ignored else None,
    )


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def stop_process(proc: subprocess.Popen[str], timeout: float = 20.0) -> tuple[str, str]:
    """SIGTERM, then wait; kill (by pid, ours) only if it does not exit."""
    if proc.poll() is None:
        proc.terminate()
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()


class StateWatcher:
    """Callback for a subscriber on ``<ns>/base/state``: keeps every decoded document."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.states: list[State] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        doc = codec.decode_base_state(sample.payload.to_bytes())
        with self._cond:
            self.states.append(doc)
            self._cond.notify_all()

    def wait_for(self, predicate: Callable[[State], bool], timeout: float, since: int = 0) -> int:
        """Index of the first state at or after ``since`` satisfying ``predicate``."""
        found: list[int] = []

        def seen() -> bool:
            found[:] = [i for i in range(since, len(self.states)) if predicate(self.states[i])][:1]
            return bool(found)

        with self._cond:
            assert self._cond.wait_for(seen, timeout), f"no such state within {timeout} s"
            return found[0]

    def snapshot(self) -> list[State]:
        with self._cond:
            return list(self.states)


class AliveWatcher:
    """Callback for a liveliness subscriber: keeps (key, 'PUT' | 'DELETE') events."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.events: list[tuple[str, str]] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self.events.append((str(sample.key_expr), str(sample.kind).rsplit(".", 1)[-1]))
            self._cond.notify_all()

    def wait_for(self, event: tuple[str, str], timeout: float) -> None:
        with self._cond:
            assert self._cond.wait_for(lambda: event in self.events, timeout), self.events

"""The one line a command says when numba compiles the per-hop code (a machine's first run).

The front-end, the tracker and the control law compile their loops with numba when they are
built (``cache=True``): on the first run on a machine that takes tens of seconds, later runs
load the machine code from the cache. ``compile_notice`` wraps a build: at the first compile
that numba starts inside it (numba's ``"numba:compile"`` event, which a cache hit does not
raise), one warning line says what is being compiled and where it is kept. Once per process,
and only in the main one (the workers of an experiment load what their parent compiled).
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import multiprocessing
import subprocess
import sys
import threading
from collections.abc import Iterator
from typing import Any

from numba.core import event

log = logging.getLogger("aural_servo.compile")

_said = threading.Event()
_BUILD_LAW = "from service.compiling import build_law; build_law()"


def cache_place() -> str:
    """Where numba keeps the machine code: ``NUMBA_CACHE_DIR``, else beside the modules."""
    import numba

    folder = numba.config.CACHE_DIR
    return folder or "__pycache__ beside the installed modules (NUMBA_CACHE_DIR moves it)"


def notice_line() -> str:
    """The notice: what is being compiled, and where it is kept. One line for the whole
    chain: a first run goes on to compile what the builds after this one need."""
    return ("compiling the front-end, tracker and control law with numba for this machine "
            f"(first run only; cached in {cache_place()})")


def build_law() -> None:
    """Compile (or load) the control law's code into numba's cache: a law at an arbitrary
    home, whose hop has the types of every law's (``control.law.ServoLaw``)."""
    from service.control.config import ControlConfig
    from service.control.law import ServoLaw

    ServoLaw.for_home(ControlConfig(), [1e-4, -2e-4], 6e-4)


def _stop(builder: subprocess.Popen[bytes]) -> None:
    """At exit: end the law's compile if it still runs (its cache entries are written whole)."""
    builder.terminate()
    builder.wait()


class _FirstCompile(event.Listener):
    """Logs ``notice_line()`` when the first compile starts (``law_follows``: and starts
    ``build_law`` in a second process)."""

    def __init__(self, law_follows: bool) -> None:
        self.law_follows = law_follows

    def on_start(self, event: Any) -> None:
        if not _said.is_set():
            _said.set()
            log.warning(notice_line())
            if self.law_follows:  # silent: should it fail, the law compiles here later
                builder = subprocess.Popen([sys.executable, "-c", _BUILD_LAW],
                                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                atexit.register(_stop, builder)

    def on_end(self, event: Any) -> None:
        """Nothing to say when a compile ends."""


@contextlib.contextmanager
def compile_notice(law_follows: bool = False) -> Iterator[None]:
    """Run the block; log ``notice_line()`` (once per process) if numba compiles in it.
    ``law_follows``: a control law is built after the block, so its compile starts now."""
    if _said.is_set() or multiprocessing.parent_process() is not None:
        yield
        return
    with event.install_listener("numba:compile", _FirstCompile(law_follows)):
        yield

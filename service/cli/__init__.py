"""The ``aural-servo`` command line.

Each sub-command lives in its own module ``service/cli/cmd_<name>.py`` exposing
``register(subparsers)``; that function adds a parser whose ``handler(args) -> int`` parses
nothing more than arguments and hands a typed config to a ``main(conf)``-style function.
Every user mistake ends as one line on stderr and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import contextvars
import gc
import importlib
import logging
import os
import pkgutil
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import NoReturn

from service.blas import default_to_one_blas_thread

default_to_one_blas_thread()  # before any command imports numpy

from service import __version__  # noqa: E402
from service.errors import AuralServoError  # noqa: E402

EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what a shell reports for a writer killed by it
EXIT_JOIN_S = 1.0  # at exit, threads still running get this long before the process goes [s]


class OneLineArgumentParser(argparse.ArgumentParser):
    """argparse parser whose usage errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USER_ERROR, f"{self.prog}: error: {message}\n")


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The command line's parser. With ``argv`` naming a command, only that command's module
    is imported (a command's module imports what it needs: scipy, numba, zenoh — a second or
    two), so that a mistyped option is refused at once; otherwise (no command, a typo) every
    command is registered."""
    parser = OneLineArgumentParser(
        prog="aural-servo",
        description="Drive a robot base from sound alone, with two microphones.",
    )
    parser.add_argument("--version", action="version", version=f"aural-servo {__version__}")
    commands = parser.add_subparsers(
        title="commands", dest="command", metavar="COMMAND", parser_class=OneLineArgumentParser
    )
    commands.required = True
    words = tuple(sys.argv[1:] if argv is None else argv)
    first = _first_positional(words)
    token = _words_after_command.set(words[first + 1:] if first is not None else ())
    try:
        for name in named_modules(__name__, "cmd_", words):
            importlib.import_module(f"{__name__}.{name}").register(commands)
    finally:
        _words_after_command.reset(token)
    return parser


_words_after_command: contextvars.ContextVar[tuple[str, ...]] = contextvars.ContextVar(
    "words_after_command", default=()
)


def _first_positional(words: Sequence[str]) -> int | None:
    return next((i for i, word in enumerate(words) if not word.startswith("-")), None)


def named_modules(package: str, prefix: str, words: Sequence[str]) -> list[str]:
    """The modules ``<package>.<prefix><name>`` to register for a command line whose words
    are ``words``: the one its first positional word names, or all of them when it names none
    (no command, a typo: the parser then lists them all)."""
    found = importlib.import_module(package).__path__
    names = sorted(m.name for m in pkgutil.iter_modules(found) if m.name.startswith(prefix))
    first = _first_positional(words)
    named = f"{prefix}{words[first]}" if first is not None else None
    return [named] if named in names else names


def words_after_command() -> tuple[str, ...]:
    """While a command's module registers its parser: the words of the command line after
    the command's name (``bench`` registers only the benchmark they name)."""
    return _words_after_command.get()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    try:
        args = build_parser(argv).parse_args(argv)
    except KeyboardInterrupt:  # while the commands are imported (seconds on a busy machine)
        return _interrupted("aural-servo")
    command = " ".join(filter(None, ("aural-servo", args.command, getattr(args, "bench", None))))
    try:
        return int(args.handler(args) or 0)
    except AuralServoError as exc:
        print(f"{command}: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        return _interrupted(command)
    except BrokenPipeError:  # the reader went away (``replay ... | head``): stop quietly
        _silence_stdout()
        return EXIT_BROKEN_PIPE


def _interrupted(command: str) -> int:
    """Ctrl-C: one line, no traceback, the shell's exit code for SIGINT."""
    print(f"{command}: interrupted", file=sys.stderr, flush=True)
    return EXIT_INTERRUPTED


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's final flush of the data still
    buffered for the closed pipe raises nothing (Python's documented remedy)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


def run() -> None:
    # A parent that starts us in the background (a script's `cmd &`, some CI runners) passes
    # SIGINT ignored, and Python then installs no KeyboardInterrupt handler: `kill -INT` did
    # nothing while the base waited for its router. Every command must stop on SIGINT, so the
    # handler is installed whatever was inherited.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    exit_now(main())


def exit_now(code: int) -> NoReturn:
    """Exit with ``code`` within ``EXIT_JOIN_S`` whatever is still running. The interpreter's
    own exit waits for every non-daemon thread, and Zenoh's callback threads are such threads:
    those of a session that could not close (its router went away) would keep the process for
    ever, deaf to SIGINT and SIGTERM. They get ``EXIT_JOIN_S``, then the process ends without
    them. The heap is frozen first, so that the exit does not collect it (numba, scipy, the
    room: 2 s of the 2.1 s from SIGINT to the end of a `run` on a loaded 2-core host)."""
    gc.freeze()
    others = [t for t in threading.enumerate() if t is not threading.main_thread() and not t.daemon]
    deadline = time.monotonic() + EXIT_JOIN_S
    try:
        for thread in others:
            thread.join(max(0.0, deadline - time.monotonic()))
    except KeyboardInterrupt:  # a second Ctrl-C: leave at once
        pass
    if any(thread.is_alive() for thread in others):
        logging.shutdown()
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):  # a closed pipe or stream
                stream.flush()
        os._exit(code)
    sys.exit(code)

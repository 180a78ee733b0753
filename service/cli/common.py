"""Helpers shared by the daemon's commands (not a command module: no ``cmd_`` prefix)."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel, ValidationError

from service.errors import ConfigError
from service.logs import setup_logging

if TYPE_CHECKING:
    from service.bus.config import BusConfig
    from service.config import ServiceConfig


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Help that ends each option's line with its default, when it has one worth showing (not
    None, not the False of a switch) and the text does not already say it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            "%(default)" in text
            or "default" in text.lower()
            or default is None
            or default is False
            or default is argparse.SUPPRESS
            or not action.option_strings
        ):
            return action.help
        shown = " ".join(map(str, default)) if isinstance(default, list | tuple) else "%(default)s"
        return f"{text} (default: {shown})"


def add_config_argument(parser: argparse.ArgumentParser, required: bool = False) -> None:
    parser.add_argument(
        "--config",
        type=Path,
        required=required,
        help="TOML configuration (see deploy/config/); AURAL_SERVO__SECTION__KEY overrides",
    )


def add_logging_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--log-level", default="info", choices=["debug", "info", "warning", "error"]
    )
    parser.add_argument(
        "--plain-logs", action="store_true", help="human-readable logs instead of JSON lines"
    )


def setup_from_args(args: argparse.Namespace) -> None:
    setup_logging(args.log_level, structured=not args.plain_logs)


def config_from_args(args: argparse.Namespace) -> ServiceConfig:
    from service.config import load_config

    return load_config(args.config)


def bounded_by_duration(bus: BusConfig, duration_s: float | None) -> BusConfig:
    """``bus`` whose session gives up waiting for its router within ``duration_s`` [s] (a
    command's ``--duration`` bounds the whole run, the wait included); unchanged for None or
    for a shorter ``connect_timeout_s`` of its own. A Zenoh file's ``connect.timeout_ms`` is
    overridden, as the field is."""
    if duration_s is None or (bus.connect_timeout_s or math.inf) <= duration_s:
        return bus
    return bus.model_copy(update={"connect_timeout_s": duration_s})


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM (the daemon then publishes a zero twist and exits)."""
    stop = threading.Event()
    handler = _Setter(stop)
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


class _Setter:
    """A signal handler that sets ``stop`` from a thread of its own. A Python signal handler
    runs on the main thread between two bytecodes, possibly inside ``stop.wait()`` just as it
    takes back the event's lock: ``stop.set()`` there waits for that lock for ever (a daemon
    hung that way on SIGINT). The handler only writes a byte to a pipe, which takes no lock;
    the thread reading it sets the event. ``close()`` ends the thread without setting it."""

    def __init__(self, stop: threading.Event) -> None:
        self._read, self._write = os.pipe()
        threading.Thread(target=self._watch, args=(stop,), name="aural-signals",
                         daemon=True).start()

    def _watch(self, stop: threading.Event) -> None:
        if os.read(self._read, 1):  # b"" once closed
            stop.set()
        os.close(self._read)

    def __call__(self, signum: int, frame: object) -> None:
        with contextlib.suppress(OSError):  # closed: the block that installed it is over
            os.write(self._write, b"\0")

    def close(self) -> None:
        os.close(self._write)


# --------------------------------------------------------------------- argument types and paths
# argparse calls a ``type`` with the text of an option; an ArgumentTypeError becomes one usage
# line and exit 2 before the command runs. Defaults that are not strings skip the type, so a
# command can keep a default the user may not type (``0`` = "choose for me").


def finite_float(text: str) -> float:
    """argparse type: a finite number (nan and inf would slip through every comparison)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (a duration [s] or [h], a length of audio, ...)."""
    value = finite_float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0 (a pause [s] that may be none)."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be zero or more, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1 (a count of samples, runs, blocks, ...)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text!r}")
    return value


def seconds_at_least(minimum_s: float) -> Callable[[str], float]:
    """argparse type: a finite duration of at least ``minimum_s`` [s]."""

    def check(text: str) -> float:
        value = finite_float(text)
        if value < minimum_s:
            raise argparse.ArgumentTypeError(f"must be at least {minimum_s:g} s, got {text!r}")
        return value

    return check


def checked_by(model: type[BaseModel], field: str,
               parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """argparse type: ``parse`` the text, then let ``model`` check the value as its ``field``
    (the bounds stay the model's own, checked before a command builds the model late)."""

    def check(text: str) -> Any:
        value = parse(text)
        try:
            model(**{field: value})
        except ValidationError as exc:
            reason = exc.errors()[0]["msg"]
            if reason.startswith("Input should be "):
                reason = "must be " + reason.removeprefix("Input should be ")
            raise argparse.ArgumentTypeError(f"{reason}, got {text!r}") from None
        return value

    return check


def check_output_file(path: Path, option: str) -> None:
    """Raise ConfigError unless a file can be written at ``path``; call it before the job, so
    that a typo in ``option`` costs a second, not the job. Leaves things as they were: an
    existing file is opened for appending (not truncated), a new one created and removed."""
    if path.is_dir():
        raise ConfigError(f"{option} {path} is a folder, not a file")
    folder = path.parent
    if not folder.is_dir():
        raise ConfigError(f"{option} {path}: no such folder {folder}")
    existed = path.exists() or path.is_symlink()  # a dangling link is the user's: kept
    try:
        with path.open("ab"):
            pass
    except OSError as exc:
        reason = exc.strerror or exc
        raise ConfigError(f"{option} {path}: cannot write this file ({reason})") from None
    if not existed:
        path.unlink(missing_ok=True)


def check_output_folder(path: Path, option: str) -> None:
    """Raise ConfigError unless ``path`` is, or can be created as, a folder we can write
    files in; called before the job. Leaves nothing behind: it probes the folder, or the
    nearest folder above it that exists, with a temporary file or folder."""
    existing = path
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if existing == path and not path.is_dir():
        raise ConfigError(f"{option} {path} exists and is not a folder")
    if not existing.is_dir():
        raise ConfigError(f"{option} {path}: {existing} is a file, not a folder")
    try:
        if existing == path:
            tempfile.TemporaryFile(dir=path).close()
        else:
            os.rmdir(tempfile.mkdtemp(dir=existing))
    except OSError as exc:
        action = "write in" if existing == path else "create"
        reason = exc.strerror or exc
        raise ConfigError(f"{option} {path}: cannot {action} this folder ({reason})") from None


@contextmanager
def signals_set(stop: threading.Event) -> Iterator[None]:
    """Set ``stop`` on SIGINT and SIGTERM while inside the block."""
    handler = _Setter(stop)
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, before in previous.items():
            signal.signal(sig, before)
        handler.close()

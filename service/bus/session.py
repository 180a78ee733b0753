"""A Zenoh session from a :class:`BusConfig`, always closed (a process whose callback subscriber's
session is never closed hangs at exit), scouting off unless asked for."""

from __future__ import annotations

import json
import logging
import math
import re
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, cast

import zenoh

from service.bus.config import DEFAULT_ROUTER_ENDPOINT, BusConfig, SessionMode
from service.errors import BusError, ConfigError

DEFAULT_ROUTER_LISTEN = ("tcp/127.0.0.1:7447",)
RETRY_S = 0.5  # while a client waits for its router, the caller's thread wakes this often [s]
CLOSE_TIMEOUT_S = 2.0  # a session still closing after this is left to the process's exit [s]
WAIT_NOTICE_S = 5.0  # a wait allowed to last longer than this is logged [s]

ZENOH_DEFAULT_MODE = SessionMode.PEER  # what Zenoh runs when its configuration names no mode

Endpoints = tuple[SessionMode, tuple[str, ...], tuple[str, ...]]  # (mode, listen, connect)

log = logging.getLogger("aural_servo.bus")

_RUST_SOURCE = re.compile(r"\s+at \S+\.rs:\d+(?::\d+)?")  # Zenoh's " at /root/.cargo/...rs:388"


def zenoh_message(exc: Exception) -> str:
    """A Zenoh error in one line, without the Rust source locations Zenoh appends."""
    return " ".join(_RUST_SOURCE.sub("", str(exc)).split())


def _default_endpoints(config: BusConfig) -> Endpoints:
    """(mode, listen, connect) of the fields set, else the loopback defaults used without a Zenoh
    file: a client connecting to the router on tcp/127.0.0.1:7447; a router listens on
    tcp/127.0.0.1:7447 and connects nowhere."""
    mode = config.mode or SessionMode.CLIENT
    if mode is SessionMode.ROUTER:
        default_listen: tuple[str, ...] = DEFAULT_ROUTER_LISTEN
        default_connect: tuple[str, ...] = ()
    else:
        default_listen, default_connect = (), (DEFAULT_ROUTER_ENDPOINT,)
    listen = config.listen if config.listen is not None else default_listen
    connect = config.connect if config.connect is not None else default_connect
    return mode, listen, connect


def resolved_endpoints(config: BusConfig) -> Endpoints:
    """(mode, listen, connect) the session of ``config`` really uses, read back from the
    zenoh.Config it is opened with: the Zenoh file's values with the fields set over them, or
    the loopback defaults without a file. ConfigError for a missing or invalid file."""
    return endpoints_of(build_zenoh_config(config))


def endpoints_of(conf: zenoh.Config) -> Endpoints:
    """(mode, listen, connect) of a zenoh.Config; an endpoint list given per mode
    (``{router: [...], peer: [...]}``) is read for the config's own mode."""
    mode_name = json.loads(conf.get_json("mode"))
    mode = SessionMode(mode_name) if mode_name else ZENOH_DEFAULT_MODE
    listen = _endpoints_for(conf, "listen/endpoints", mode)
    return mode, listen, _endpoints_for(conf, "connect/endpoints", mode)


def _endpoints_for(conf: zenoh.Config, key: str, mode: SessionMode) -> tuple[str, ...]:
    value = json.loads(conf.get_json(key))
    if isinstance(value, dict):
        value = value.get(mode.value) or []  # Zenoh gives a mode left out no endpoint
    # a connect entry may be a group of locators (a list): shown as Zenoh spells it
    return tuple(e if isinstance(e, str) else json.dumps(e) for e in value)


def _base_config(config: BusConfig) -> zenoh.Config:
    path = config.zenoh_config_file
    if path is None:
        return zenoh.Config()
    if not path.is_file():
        raise ConfigError(f"Zenoh configuration file not found: {path}")
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ConfigError(
            f"invalid Zenoh configuration file {path}: {zenoh_message(exc)}"
        ) from exc


def build_zenoh_config(config: BusConfig) -> zenoh.Config:
    """The zenoh.Config of ``config``: the JSON5 file if any, then mode and endpoints (those set,
    or the loopback defaults without a file), then the scouting switches (always)."""
    conf = _base_config(config)
    has_file = config.zenoh_config_file is not None
    mode, listen, connect = _default_endpoints(config)
    overrides: dict[str, object] = {}
    if config.mode is not None or not has_file:
        overrides["mode"] = mode.value
    if config.listen is not None or not has_file:
        overrides["listen/endpoints"] = list(listen)
    if config.connect is not None or not has_file:
        overrides["connect/endpoints"] = list(connect)
    if config.connect_timeout_s is not None or not has_file:
        timeout = config.connect_timeout_s
        overrides["connect/timeout_ms"] = -1 if timeout is None else round(timeout * 1000)
    overrides["scouting/multicast/enabled"] = config.multicast_scouting
    overrides["scouting/gossip/enabled"] = config.gossip_scouting
    for key, value in overrides.items():
        try:
            conf.insert_json5(key, json.dumps(value))
        except zenoh.ZError as exc:
            raise ConfigError(f"Zenoh rejected {key}={value!r}: {zenoh_message(exc)}") from exc
    return conf


@contextmanager
def open_session(config: BusConfig) -> Iterator[zenoh.Session]:
    """``with open_session(bus_config) as session:`` a Zenoh session, closed on exit.

    Raises BusError when Zenoh cannot open it (port in use, connect timeout ...). A client
    waits for its router (``connect_timeout_s``, None: for ever; with a Zenoh file, the
    file's ``connect.timeout_ms`` unless the field is set) in short attempts, so Ctrl-C works
    while it waits; a peer opens at once and keeps trying to connect in the background.
    """
    conf = build_zenoh_config(config)  # once: a Zenoh file is read here
    wait = _client_wait(conf)
    session = _open_once(config, conf) if wait is None else _open_waiting(config, conf, *wait)
    try:
        yield session
    finally:
        close_session(session)


def close_session(session: zenoh.Session, timeout_s: float = CLOSE_TIMEOUT_S) -> None:
    """Close ``session``, waiting at most ``timeout_s`` [s]. Zenoh's own close can wait 10 s
    for a router that is going away (one that holds the link but no longer answers) and then
    raises: here it runs in a helper thread that the caller's thread joins in short waits
    (signal handlers run between them), and a close that fails or is still going at
    ``timeout_s`` is one WARNING line, never a traceback; the command line's exit
    (``service.cli.exit_now``) does not wait for the callback threads such a session keeps."""
    failure: list[str] = []

    def close_it() -> None:
        try:
            session.close()
        except zenoh.ZError as exc:
            failure.append(zenoh_message(exc))

    closer = threading.Thread(target=close_it, name="zenoh-close", daemon=True)
    closer.start()
    deadline = time.monotonic() + timeout_s
    while closer.is_alive() and (left := deadline - time.monotonic()) > 0:
        closer.join(min(left, RETRY_S))
    if closer.is_alive():
        failure.append(f"still closing after {timeout_s:g} s")
    if failure:
        log.warning("the Zenoh session did not close cleanly (%s); its router is probably "
                    "gone", failure[0])


def _open_error(config: BusConfig, exc: Exception) -> BusError:
    mode, listen, connect = resolved_endpoints(config)
    return BusError(
        f"cannot open the Zenoh session ({mode.value}, listen {list(listen)}, connect "
        f"{list(connect)}): {zenoh_message(exc)}"
    )


def _open_once(config: BusConfig, conf: zenoh.Config) -> zenoh.Session:
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise _open_error(config, exc) from exc


def _client_wait(conf: zenoh.Config) -> tuple[float, tuple[str, ...]] | None:
    """(how long [s] a client may wait for its router, inf: for ever; the endpoints it
    connects to), read from the zenoh.Config it opens (a Zenoh file's values included); None
    for a session that opens at once (a peer, a router, a client that tries only once)."""
    mode, _, connect = endpoints_of(conf)
    if mode is not SessionMode.CLIENT or not connect:
        return None
    timeout_ms = json.loads(conf.get_json("connect/timeout_ms"))
    if isinstance(timeout_ms, dict):  # given per mode
        timeout_ms = timeout_ms.get(mode.value)
    if not isinstance(timeout_ms, int | float) or timeout_ms == 0:  # Zenoh's client default
        return None
    return (math.inf if timeout_ms < 0 else timeout_ms / 1000), connect


def _open_waiting(
    config: BusConfig, conf: zenoh.Config, timeout_s: float, connect: tuple[str, ...]
) -> zenoh.Session:
    """One zenoh.open with the whole timeout, in a helper thread that the caller's thread
    joins in short waits: its signal handlers run between them (Ctrl-C while a client waits),
    and a handshake slower than one wait still completes (attempts of ``RETRY_S`` each
    restarted it: a slow link or TLS never connected). A session that opens after the caller
    gave up (an interrupt) is closed at once."""
    outcome: dict[str, Any] = {}
    lock = threading.Lock()  # the session is kept, or closed, exactly once

    def open_it() -> None:
        try:
            session = zenoh.open(conf)
        except zenoh.ZError as exc:
            outcome["error"] = exc
            return
        with lock:
            if outcome.get("given_up"):
                session.close()
            else:
                outcome["session"] = session

    opener = threading.Thread(target=open_it, name="zenoh-open", daemon=True)
    opener.start()
    try:
        opener.join(RETRY_S)
        # said once, as a silent wait looks like a hang; not for a short probe (doctor's),
        # which reports on its own
        if opener.is_alive() and timeout_s > WAIT_NOTICE_S:
            log.warning("waiting for the Zenoh router at %s (start one with 'aural-servo "
                        "router'; bus.connect_timeout_s, or a Zenoh file's connect.timeout_ms, "
                        "bounds the wait)", ", ".join(connect))
        while opener.is_alive():
            opener.join(RETRY_S)
    except BaseException:
        with lock:
            outcome["given_up"] = True
            if "session" in outcome:
                outcome.pop("session").close()
        raise
    if "error" in outcome:
        raise _open_error(config, outcome["error"]) from outcome["error"]
    return cast(zenoh.Session, outcome["session"])

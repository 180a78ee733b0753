"""Loopback ports and Zenoh endpoints for the tests (127.0.0.1 only, NOTES.md)."""

from __future__ import annotations

import socket


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listened on a moment ago (bind to 0, read, close)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def endpoint(port: int) -> str:
    """The Zenoh TCP endpoint on 127.0.0.1:``port``."""
    return f"tcp/127.0.0.1:{port}"

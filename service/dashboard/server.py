"""The dashboard's web server: one page, its static files, and ``/events`` (server-sent events).

Standard library only (``http.server.ThreadingHTTPServer``, one thread per connection). Read
only: GET and HEAD; anything else is 405. The static files are read once at start, from the
package (``service/dashboard/static``), and served from memory; nothing from the network.
"""

from __future__ import annotations

import http.server
import mimetypes
import socket
import threading
from importlib import resources
from typing import Any

from service.dashboard.feed import Feed

BATCH_HZ = 20.0  # the events of the bus go to the pages in batches at most this often [1/s]
HEALTH_PERIOD_S = 0.25  # a health event this often at least: the page's clock of silence [s]
WAIT_S = 1.0  # a page's thread checks for the server's stop at least this often [s]
RETRY_MS = 1000  # how soon a browser reconnects after losing /events [ms]


def static_files() -> dict[str, tuple[bytes, str]]:
    """URL path -> (bytes, content type) of every file under static/ ('/' is index.html)."""
    root = resources.files("service.dashboard") / "static"
    files: dict[str, tuple[bytes, str]] = {}

    def walk(folder: Any, prefix: str) -> None:
        for entry in folder.iterdir():
            if entry.is_dir():
                walk(entry, f"{prefix}{entry.name}/")
            else:
                kind = mimetypes.guess_type(entry.name)[0] or "application/octet-stream"
                if kind.startswith("text/") or kind.endswith("javascript"):
                    kind += "; charset=utf-8"
                files[f"{prefix}{entry.name}"] = (entry.read_bytes(), kind)

    walk(root, "/static/")
    files["/"] = files["/static/index.html"]
    return files


class _Handler(http.server.BaseHTTPRequestHandler):
    server: DashboardServer
    protocol_version = "HTTP/1.1"

    def log_message(self, *args: Any) -> None:
        pass  # one line per request on stderr would drown the service's logs

    def do_HEAD(self) -> None:
        self._static(body=False)

    def do_GET(self) -> None:
        if self.path.split("?", 1)[0] == "/events":
            self._events()
        else:
            self._static(body=True)

    def _refuse(self) -> None:
        self.send_error(405, "the dashboard is read-only")

    do_POST = do_PUT = do_DELETE = do_PATCH = _refuse  # noqa: N815

    def _static(self, body: bool) -> None:
        found = self.server.files.get(self.path.split("?", 1)[0])
        if found is None:
            self.send_error(404)
            return
        data, kind = found
        self.send_response(200)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "no-cache")
        self.end_headers()
        if body:
            self.wfile.write(data)

    def _events(self) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-cache")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        feed, stopping = self.server.feed, self.server.stopping
        client = feed.connect()
        try:
            self.wfile.write(f"retry: {RETRY_MS}\n\n".encode())
            while not stopping.is_set():
                events = client.wait(WAIT_S)
                if events:
                    self.wfile.write(b"".join(events))
                    self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, TimeoutError, OSError):
            pass  # the page went away
        finally:
            client.close()


class DashboardServer(http.server.ThreadingHTTPServer):
    """``DashboardServer((host, port), feed)``; ``serve_forever()`` in a thread (it flushes
    the feed to the pages from another, at most BATCH_HZ), ``stop()`` ends it and every open event
    stream. Port 0 picks a free one (see ``url``)."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, address: tuple[str, int], feed: Feed) -> None:
        self.feed = feed
        self.files = static_files()
        self.stopping = threading.Event()
        if ":" in address[0]:
            self.address_family = socket.AF_INET6
        super().__init__(address, _Handler)

    def serve_forever(self, poll_interval: float = 0.5) -> None:
        pump = threading.Thread(target=self._pump, name="dashboard-pump", daemon=True)
        pump.start()
        try:
            super().serve_forever(poll_interval)
        finally:
            self.stopping.set()
            pump.join()

    def _pump(self) -> None:
        """``feed.flush()`` as soon as an event is queued (or HEALTH_PERIOD_S passed), then
        1 / BATCH_HZ s for more to gather, until ``stopping``: a status that comes alone goes
        at once, a burst goes as one batch."""
        while not self.stopping.is_set():
            self.feed.wait_pending(HEALTH_PERIOD_S)
            self.feed.flush()
            if self.stopping.wait(1.0 / BATCH_HZ):
                return

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        host = f"[{host}]" if ":" in str(host) else host
        return f"http://{host}:{port}/"

    def stop(self) -> None:
        self.stopping.set()
        self.shutdown()
        self.server_close()

"""Structured logging: one JSON object per line on stderr (or plain text for humans)."""

from __future__ import annotations

import json
import logging
import sys
import time
from typing import Any


class JsonFormatter(logging.Formatter):
    """{"t": unix time [s], "level", "logger", "msg", ...extra fields passed as ``fields``}."""

    def format(self, record: logging.LogRecord) -> str:
        doc: dict[str, Any] = {
            "t": round(record.created, 3),
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        fields = getattr(record, "fields", None)
        if isinstance(fields, dict):
            doc.update(fields)
        return json.dumps(doc, default=str)


def setup_logging(level: str = "info", structured: bool = True) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(
        JsonFormatter() if structured else logging.Formatter("%(levelname)s %(message)s")
    )
    root = logging.getLogger("aural_servo")
    root.handlers[:] = [handler]
    root.setLevel(level.upper())
    root.propagate = False


class MetricsLogger:
    """Logs the runner's metrics every ``period_s`` [s] (called from the publishing thread)."""

    def __init__(self, logger: logging.Logger, period_s: float = 5.0) -> None:
        self._log = logger
        self._period = period_s
        self._next = time.monotonic() + period_s

    def maybe_log(self, fields: dict[str, Any]) -> None:
        now = time.monotonic()
        if now >= self._next:
            self._next = now + self._period
            self._log.info("metrics", extra={"fields": fields})

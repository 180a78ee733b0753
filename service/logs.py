"""Structured logging: one JSON object per line on stderr (or plain text for humans).

Both formats carry the same information: the message and the ``fields`` passed with
``extra={"fields": {...}}`` (JSON members, or ``key=value`` pairs after the plain message).
"""

from __future__ import annotations

import json
import logging
import math
import numbers
import sys
import time
from typing import Any


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float (NaN, ±inf) replaced by None, recursively through
    dicts, lists and tuples (dict keys made strings), numpy scalars and arrays made plain; what
    is left that JSON has no type for is turned into its ``str`` by the formatter."""
    if isinstance(value, bool | int | str) or value is None:
        return value
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        number = float(value)
        return number if math.isfinite(number) else None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist"):  # a numpy array
        return json_safe(value.tolist())
    return value


class JsonFormatter(logging.Formatter):
    """{"t": unix time [s], "level", "logger", "msg", ...extra fields passed as ``fields``,
    "exception": the traceback of ``log.exception``}; always valid JSON: a non-finite number
    is written as null. A field never replaces one of the standard keys (it is kept as
    ``field_<name>``)."""

    def format(self, record: logging.LogRecord) -> str:
        doc: dict[str, Any] = {
            "t": round(record.created, 3),
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        fields = getattr(record, "fields", None)
        if isinstance(fields, dict):
            for key, value in json_safe(fields).items():
                doc[f"field_{key}" if key in _STANDARD_KEYS else key] = value
        if record.exc_info:
            doc["exception"] = self.formatException(record.exc_info)
        return json.dumps(doc, default=str, allow_nan=False)


_STANDARD_KEYS = frozenset(("t", "level", "logger", "msg", "exception"))


def plain_value(value: Any) -> str:
    """One field value for the plain format: floats to 6 significant digits (``%g``), text
    quoted when it is empty or has spaces, ``=`` or quotes, lists as ``[a,b]`` and dicts (in a
    list) as ``{k=v,...}``; None as ``null``."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        return f"{float(value):g}"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}={plain_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list | tuple):
        return "[" + ",".join(plain_value(v) for v in value) + "]"
    text = str(value)
    if not text or any(c.isspace() or c in "=\"',[]{}" for c in text):
        return json.dumps(text)
    return text


def plain_fields(fields: dict[str, Any], prefix: str = "") -> list[str]:
    """``key=value`` pairs of ``fields``, nested dicts flattened into dotted keys
    (``runner.hops=12``)."""
    pairs: list[str] = []
    for key, value in fields.items():
        if isinstance(value, dict) and value:
            pairs.extend(plain_fields(value, f"{prefix}{key}."))
        else:
            pairs.append(f"{prefix}{key}={plain_value(value)}")
    return pairs


class PlainFormatter(logging.Formatter):
    """``LEVEL message key=value ...``: the message, then its ``fields`` (see plain_fields)."""

    def __init__(self) -> None:
        super().__init__("%(levelname)s %(message)s")

    def format(self, record: logging.LogRecord) -> str:
        line = super().format(record)
        fields = getattr(record, "fields", None)
        if not isinstance(fields, dict) or not fields:
            return line
        head, sep, rest = line.partition("\n")  # a traceback stays after the fields
        return " ".join([head, *plain_fields(fields)]) + sep + rest


def setup_logging(level: str = "info", structured: bool = True) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter() if structured else PlainFormatter())
    root = logging.getLogger("aural_servo")
    root.handlers[:] = [handler]
    root.setLevel(level.upper())
    root.propagate = False


class PeriodTimer:
    """Says when a periodic log line is due, every ``period_s`` [s] from its creation."""

    def __init__(self, period_s: float = 5.0) -> None:
        self._period = period_s
        self._next = time.monotonic() + period_s

    def due(self) -> bool:
        """True once per period (then the next period starts)."""
        now = time.monotonic()
        if now < self._next:
            return False
        self._next = now + self._period
        return True

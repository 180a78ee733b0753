"""The log formats: the plain one carries the JSON one's fields, and every JSON line is valid
JSON, non-finite numbers included."""

from __future__ import annotations

import json
import logging
import math
import sys
from collections.abc import Iterator

import numpy as np
import pytest

from service.logs import JsonFormatter, PlainFormatter, setup_logging

STATUS = {
    "time_s": 12.3456789,
    "state": "hold",
    "reason": "no_audio",
    "detail": "capture device 'mics': cannot open",
    "sources": [{"tau_s": 4.99e-4, "confidence": 0.9, "state": "locked"}],
    "error_norm_s": None,
    "runner": {"blocks_in": 640, "blocks_dropped": 2, "realtime_factor": 31.25},
}


def record(fields: dict, msg: str = "metrics", level: int = logging.INFO) -> logging.LogRecord:
    rec = logging.LogRecord("aural_servo.daemon", level, __file__, 1, msg, None, None)
    rec.fields = fields
    return rec


@pytest.fixture
def restore_logging() -> Iterator[None]:
    root = logging.getLogger("aural_servo")
    saved = (root.handlers[:], root.level, root.propagate)
    yield
    root.handlers[:], root.level, root.propagate = saved[0], saved[1], saved[2]


def test_plain_logs_print_the_fields(capsys, restore_logging) -> None:
    setup_logging("info", structured=False)
    log = logging.getLogger("aural_servo.cli")
    log.info("summary", extra={"fields": {"hops": 120, "end": "end_of_stream", "errors": []}})
    log.info("metrics", extra={"fields": STATUS})
    log.info("serving")
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == "INFO summary hops=120 end=end_of_stream errors=[]"
    assert lines[1] == (
        "INFO metrics time_s=12.3457 state=hold reason=no_audio"
        " detail=\"capture device 'mics': cannot open\""
        " sources=[{tau_s=0.000499,confidence=0.9,state=locked}] error_norm_s=null"
        " runner.blocks_in=640 runner.blocks_dropped=2 runner.realtime_factor=31.25"
    )
    assert lines[2] == "INFO serving"


def leaves(value: object, prefix: str = "") -> Iterator[tuple[str, object]]:
    if isinstance(value, dict):
        for key, item in value.items():
            yield from leaves(item, f"{prefix}{key}.")
    else:
        yield prefix.rstrip("."), value


def test_plain_line_has_every_field_of_the_json_line() -> None:
    doc = json.loads(JsonFormatter().format(record(STATUS)))
    plain = PlainFormatter().format(record(STATUS))
    for key, value in leaves({k: v for k, v in doc.items() if k not in ("t", "level", "logger")}):
        if key == "msg":
            assert plain.startswith(f"INFO {value} ")
        elif key != "sources":  # a list of dicts: checked whole above
            assert f" {key}=" in plain, (key, plain)


def test_json_lines_are_valid_json_with_non_finite_numbers() -> None:
    fields = {
        "rate": math.nan,
        "gain": math.inf,
        "nested": {"low": -math.inf, "list": [1.5, math.nan, {"deep": math.nan}], "ok": 2},
        "tuple": (math.inf, 3),
        "f32": np.float32("nan"),
        "f64": np.float64(0.25),
        "i64": np.int64(7),
        "array": np.array([1.0, np.inf]),
        "flag": True,
    }
    line = JsonFormatter().format(record(fields))
    doc = json.loads(line, parse_constant=lambda name: pytest.fail(f"{name} in {line}"))
    assert doc["rate"] is None and doc["gain"] is None
    assert doc["nested"] == {"low": None, "list": [1.5, None, {"deep": None}], "ok": 2}
    assert doc["tuple"] == [None, 3]
    assert doc["f32"] is None and doc["f64"] == 0.25 and doc["i64"] == 7
    assert doc["array"] == [1.0, None] and doc["flag"] is True
    assert doc["msg"] == "metrics" and doc["level"] == "info"


def test_json_lines_keep_tracebacks_and_the_standard_keys() -> None:
    try:
        raise ValueError("the device went away")
    except ValueError:
        record = logging.LogRecord("aural_servo.test", logging.ERROR, __file__, 1, "failed",
                                   None, exc_info=sys.exc_info())
    record.fields = {"msg": "a field called msg", "level": 3, "hops": 7}
    doc = json.loads(JsonFormatter().format(record))
    assert doc["msg"] == "failed" and doc["level"] == "error"
    assert doc["field_msg"] == "a field called msg" and doc["field_level"] == 3
    assert doc["hops"] == 7
    assert "ValueError: the device went away" in doc["exception"]

"""The dashboard's feed, views and server without a browser: what reaches a page, what a
malformed message does (counted, shown, never raised), and that the server is read-only and
self-contained (nothing fetched from the network)."""

from __future__ import annotations

import http.client
import json
import re
import subprocess
import sys
from collections.abc import Iterator

import numpy as np
import pytest

from service.bus import TwistType
from service.bus.codec import encode_base_state, encode_status, encode_twist
from service.dashboard.app import parse_http
from service.dashboard.feed import Feed
from service.dashboard.server import DashboardServer, static_files
from service.errors import ConfigError
from service.messages import AudioBlock, Twist2D
from service.sources.level import LevelMeter, dbfs


class Clock:
    """A wall clock the test sets [s]."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def status(state: str = "servoing", reason: str = "none", tau_s: float = 1e-4,
           scene: dict | None = None, time_s: float | None = 1.0) -> bytes:
    return encode_status({
        "scene": scene,
        "time_s": time_s, "state": state, "reason": reason,
        "sources": [{"tau_s": tau_s, "std_s": 2e-6, "confidence": 0.9, "state": "tracking"}],
        "error_norm_s": 3e-6, "rank": 1, "condition_number": 1.5,
        "twist": {"linear_x": 0.1, "linear_y": 0.0, "angular_z": -0.2},
        "latency_ms": {"tracker": 0.2, "servo": 0.05},
        "tau_star_s": [1.2e-4], "tau_spread_s": [1e-6],
    })


def events(payloads: list[bytes]) -> list[tuple[str, dict]]:
    """(event name, data) of encoded server-sent events."""
    out = []
    for chunk in b"".join(payloads).decode().split("\n\n"):
        match = re.fullmatch(r"event: (\w+)\ndata: (.*)", chunk, re.S)
        if match:
            out.append((match[1], json.loads(match[2])))
    return out


def test_a_status_reaches_the_page_in_microseconds_with_its_time_in_state() -> None:
    clock = Clock()
    feed = Feed(TwistType.TWIST, wall_clock=clock, clock=clock)
    client = feed.connect()
    client.wait(0.0)  # the history primer
    feed.on_status(status("identifying", "identifying"))
    clock.now += 2.5
    feed.on_status(status("identifying", "identifying"))
    clock.now += 1.0
    feed.on_status(status())
    assert not client.wait(0.0)  # nothing before the server's flush
    assert feed.flush() == 2  # one event of the three statuses, a health event
    got = [st for name, data in events(client.wait(0.1)) if name == "status" for st in data]
    assert [s["state"] for s in got] == ["identifying", "identifying", "servoing"]
    assert [s["in_state_s"] for s in got] == [0.0, 2.5, 0.0]
    assert got[-1]["sources"][0]["tau_us"] == pytest.approx(100.0)
    assert got[-1]["tau_star_us"] == pytest.approx([120.0])
    assert got[-1]["hop_ms"] == pytest.approx(0.25)


def test_the_time_in_state_starts_again_when_the_service_starts_again() -> None:
    clock = Clock()
    feed = Feed(TwistType.TWIST, wall_clock=clock, clock=clock)
    client = feed.connect()
    client.wait(0.0)  # the history primer
    for time_s in (10.0, 12.0, None, 0.5, 1.5):  # a hold without a hop, then a new service
        feed.on_status(status("identifying", "identifying", time_s=time_s))
        clock.now += 2.0
    feed.flush()
    got = [st for name, data in events(client.wait(0.1)) if name == "status" for st in data]
    assert [s["in_state_s"] for s in got] == [0.0, 2.0, 4.0, 0.0, 2.0]
    assert all("time_s" not in s for s in got)


def test_a_step_of_the_wall_clock_neither_reorders_the_times_nor_keeps_the_past() -> None:
    clock, wall = Clock(), Clock()
    feed = Feed(TwistType.TWIST, wall_clock=wall, clock=clock)
    for step in range(80):
        feed.on_status(status())
        clock.now += 1.0
        wall.now += 1.0 if step != 40 else -3600.0  # NTP sets the wall clock an hour back
    past = [st["t"] for n, d in events(feed.connect().wait(0.1)) if n == "past" for st in d]
    assert len(past) == 31 and past == sorted(past) and past[-1] == 1000.0 + 79.0
    assert feed.health()["streams"]["status"]["age_s"] == 1.0


@pytest.mark.parametrize("payload", [
    b"\xff\x00 not json",
    b'{"schema": "aural_servo.status", "version": 1}',  # no state
    encode_status({"state": "servoing", "sources": [{"tau_s": "a lot"}]}),
    encode_status({"state": "servoing", "sources": "none"}),
    encode_status({"state": "servoing", "identifying_source": True}),
    # a chart per source, a bar per channel: a page must not be asked for thousands
    encode_status({"state": "servoing", "sources": [{"tau_s": 1e-4}] * 17}),
    encode_status({"state": "servoing", "input": {"rms_dbfs": [-20.0] * 1000}}),
])
def test_a_malformed_status_is_counted_and_shown_never_raised(payload: bytes) -> None:
    feed = Feed(TwistType.TWIST)
    client = feed.connect()
    feed.flush()  # the first health event
    client.wait(0.0)  # and the history primer
    feed.on_status(payload)
    feed.on_status(status())
    health = feed.health()["streams"]["status"]
    assert (health["received"], health["malformed"]) == (2, 1)
    assert health["last_error"]
    feed.flush()
    assert [(name, len(data)) for name, data in events(client.wait(0.1))] == [("status", 1)]


def test_base_states_and_twists_are_checked_and_counted() -> None:
    clock = Clock()
    feed = Feed(TwistType.TWIST, wall_clock=clock, clock=clock, pose_rate_hz=10.0)
    client = feed.connect()
    pose = {"x": 1.0, "y": 2.0, "theta": 0.5}
    for _ in range(3):  # ~17 Hz in, at most 10 Hz to the page
        feed.on_base_state(encode_base_state({"name": "sim", "mic_pose": pose}))
        clock.now += 0.06
    feed.on_base_state(encode_base_state({"name": "sim"}))  # no pose
    feed.on_twist(encode_twist(Twist2D(0.1, 0.0, 0.0, 0.0), TwistType.TWIST))
    feed.on_twist(b"\x00\x01")
    feed.flush()
    poses = [d for name, d in events(client.wait(0.1)) if name == "pose"]
    assert len(poses) == 2 and poses[0] == {"mic_pose": pose, "t": 1000.0}
    streams = feed.health()["streams"]
    assert (streams["base"]["received"], streams["base"]["malformed"]) == (4, 1)
    assert (streams["cmd_vel"]["received"], streams["cmd_vel"]["malformed"]) == (2, 1)
    assert [p[1:] for p in events(feed.connect().wait(0.1))[0][1]] == [[1.0, 2.0]] * 2


def test_a_page_that_falls_behind_loses_its_oldest_events_counted() -> None:
    feed = Feed(TwistType.TWIST, client_limit=3, history_s=0.0)
    client = feed.connect()
    for i in range(12):
        feed.on_status(status(tau_s=i * 1e-6))
        feed.flush()  # twelve batches, the first with a health event
    got = [st["sources"][0]["tau_us"]
           for n, d in events(client.wait(0.1)) if n == "status" for st in d]
    assert got == pytest.approx([9.0, 10.0, 11.0])
    assert feed.health()["dropped_events"] == 12  # the primer's 2, a health event, 9 batches


def test_the_scene_goes_once_when_it_changes_and_to_each_page_that_connects() -> None:
    feed = Feed(TwistType.TWIST)
    client = feed.connect()
    room = {"room_size_m": [4.0, 3.0], "sources": [[1.0, 2.0]], "home": None}
    other = {**room, "room_size_m": [5.0, 3.0]}
    for scene in (room, room, other):
        feed.on_status(status(scene=scene))
    feed.flush()
    got = events(client.wait(0.1))
    assert [d["room_size_m"] for n, d in got if n == "scene"] == [[4.0, 3.0], [5.0, 3.0]]
    assert [len(d) for n, d in got if n == "status"] == [3]
    assert all("scene" not in st for n, d in got if n == "status" for st in d)
    late = events(feed.connect().wait(0.1))
    assert [d["room_size_m"] for n, d in late if n == "scene"] == [[5.0, 3.0]]
    assert [len(d) for n, d in late if n == "past"] == [3]


def test_a_page_connecting_late_gets_the_last_30_s() -> None:
    clock = Clock()
    feed = Feed(TwistType.TWIST, wall_clock=clock, clock=clock)
    for _ in range(40):
        feed.on_status(status())
        clock.now += 1.0
    past = [st for n, d in events(feed.connect().wait(0.1)) if n == "past" for st in d]
    assert len(past) == 31 and past[-1]["t"] - past[0]["t"] == 30.0


@pytest.fixture()
def server() -> Iterator[DashboardServer]:
    import threading

    srv = DashboardServer(("127.0.0.1", 0), Feed(TwistType.TWIST))
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield srv
    srv.stop()
    thread.join(2.0)


def _request(srv: DashboardServer, method: str, path: str) -> tuple[int, bytes]:
    conn = http.client.HTTPConnection(*srv.server_address[:2], timeout=5)
    conn.request(method, path)
    response = conn.getresponse()
    body = response.read()
    conn.close()
    return response.status, body


def test_the_server_serves_the_page_and_refuses_to_be_written_to(server) -> None:
    code, body = _request(server, "GET", "/")
    assert code == 200 and b"/static/dashboard.js" in body
    assert _request(server, "GET", "/static/vendor/uPlot.iife.min.js")[0] == 200
    assert _request(server, "GET", "/nowhere")[0] == 404
    for method in ("POST", "PUT", "DELETE", "PATCH"):
        assert _request(server, method, "/events")[0] == 405


def test_the_page_fetches_nothing_from_the_network() -> None:
    for path, (data, _) in static_files().items():
        if path.endswith((".html", ".js", ".css")) and "vendor" not in path:
            assert not re.search(rb"https?://", data), path
    index = static_files()["/"][0].decode()
    for ref in re.findall(r'(?:src|href)="([^"]+)"', index):
        assert ref.startswith(("/static/", "data:")), ref


@pytest.mark.parametrize("text", ["8080", "localhost:", ":8080", "host:99999", "host:http"])
def test_a_bad_http_address_is_a_config_error(text: str) -> None:
    with pytest.raises(ConfigError, match="HOST:PORT"):
        parse_http(text)


@pytest.mark.parametrize("command", [["dashboard", "--http"], ["demo", "--dashboard"]])
def test_a_bad_http_address_is_one_line_and_exit_2(command: list[str]) -> None:
    result = subprocess.run([sys.executable, "-m", "service", *command, "nowhere"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "HOST:PORT" in result.stderr


def test_the_level_of_a_sine_is_its_rms_and_peak_in_dbfs() -> None:
    t = np.arange(1600) / 16000.0
    left, right = 0.5 * np.sin(2 * np.pi * 1000 * t), 0.05 * np.sin(2 * np.pi * 1000 * t)
    block = AudioBlock(np.stack([left, right], axis=1).astype(np.float32), 0, 16000, 0.0)

    class One:
        def read(self) -> AudioBlock | None:
            return block

    meter = LevelMeter(One())
    assert meter.levels() == {"rms_dbfs": [], "peak_dbfs": []}
    assert meter.read() is block
    levels = meter.levels()
    assert levels["rms_dbfs"] == pytest.approx([dbfs(0.5 / np.sqrt(2)), dbfs(0.05 / np.sqrt(2))],
                                               abs=0.01)
    assert levels["rms_dbfs"][0] == pytest.approx(-9.03, abs=0.01)
    assert levels["peak_dbfs"] == pytest.approx([-6.02, -26.02], abs=0.01)

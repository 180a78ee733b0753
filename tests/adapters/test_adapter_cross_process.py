"""Must-show, across processes on 127.0.0.1: a twist moves the simulated base in another process;
the base stops within its timeout when the publisher goes away (SIGKILL included); malformed and
non-finite payloads are counted and ignored and the base stays stopped."""

from __future__ import annotations

import itertools
import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import pytest
import zenoh
from adapter_helpers import AliveWatcher, State, StateWatcher, spawn_base, stop_process

from service.bus import (
    BusConfig,
    SessionMode,
    TwistPublisher,
    codec,
    key_layout,
    open_session,
    wait_for_matching,
)
from service.kinematics import DriveModel, integrate_base
from service.messages import Pose2D, Twist2D
from tests.helpers.net import endpoint, free_port

pytestmark = pytest.mark.zenoh

TIMEOUT_S = 0.5
PERIOD_S = 1 / 50
KEYS = key_layout(BusConfig())

PUBLISHER = """
import sys, threading
from service.bus import BusConfig, TwistPublisher, declare_liveliness, key_layout, open_session
from service.messages import Twist2D
conf = BusConfig(connect=(sys.argv[1],), connect_timeout_s=30)
with open_session(conf) as session, TwistPublisher(session, conf) as pub:
    token = declare_liveliness(session, key_layout(conf).service_alive)
    pub.wait_for_matching(30)
    pace = threading.Event()
    while True:
        pub.publish(Twist2D(0.2, 0.0, 0.0))
        pace.wait(0.02)
"""


@dataclass
class Rig:
    """This process is the router (and the service side); the base is a child process."""

    session: zenoh.Session
    port: int
    states: StateWatcher
    alive: AliveWatcher
    base: subprocess.Popen[str]


@contextmanager
def router_with_base(*base_args: str, full_cli: bool = False) -> Iterator[Rig]:
    port = free_port()
    conf = BusConfig(mode=SessionMode.ROUTER, listen=(endpoint(port),), connect=())
    states, alive = StateWatcher(), AliveWatcher()
    with open_session(conf) as session:
        session.declare_subscriber(KEYS.base_state, states)
        session.liveliness().declare_subscriber(KEYS.alive_prefix + "/**", alive, history=True)
        base = spawn_base(port, *base_args, full_cli=full_cli)
        try:
            alive.wait_for((KEYS.adapter_alive("sim_base"), "PUT"), 30.0)
            states.wait_for(lambda s: s["reason"] == "no_command", 10.0)  # state flows to us
            yield Rig(session, port, states, alive, base)
            assert base.poll() is None, "the base died"
        finally:
            _, err = stop_process(base)
        assert base.returncode == 0, err


def _moving(state: State) -> bool:
    return any(v != 0.0 for v in state["twist"].values())


def _pose(state: State) -> Pose2D:
    return codec.pose_from_dict(state["base_pose"])


@pytest.mark.parametrize("model", [DriveModel.HOLONOMIC, DriveModel.UNICYCLE])
def test_a_published_twist_moves_the_base_in_another_process(model: DriveModel) -> None:
    with router_with_base("--model", model.value) as rig:
        states = rig.states
        with TwistPublisher(rig.session, BusConfig()) as pub:
            assert pub.wait_for_matching(10.0)
            pace = threading.Event()
            first_sent = time.monotonic()
            for _ in range(50):  # 1 s at 50 Hz
                last_sent = time.monotonic()
                pub.publish(Twist2D(0.2, 0.1, 0.0))
                pace.wait(PERIOD_S)
        stop = states.wait_for(lambda s: s["reason"] == "timeout", 5.0)
        trace = states.snapshot()[: stop + 1]
    first = next(i for i, s in enumerate(trace) if _moving(s))
    start, end = _pose(trace[first - 1]), _pose(trace[stop])
    vy = 0.1 if model is DriveModel.HOLONOMIC else 0.0
    plateau = [s["twist"] for s in trace if s["twist"]["linear_x"] == 0.2]
    assert len(plateau) >= 25 and all(t["linear_y"] == pytest.approx(vy) for t in plateau)
    # every received step is the exact integration of the twist the base reports applying
    pairs = [(a, b) for a, b in itertools.pairwise(trace) if b["steps"] == a["steps"] + 1]
    assert len(pairs) >= 0.9 * (len(trace) - 1)
    for a, b in pairs:
        twist = Twist2D(**b["twist"])
        expected = integrate_base(_pose(a), twist, b["time"] - a["time"], model)
        assert math.hypot(expected.x - _pose(b).x, expected.y - _pose(b).y) < 1e-12
    # displacement in the start frame: 0.2 m/s for the time it moved, less the 0.2 s ramp
    c, s = math.cos(start.theta), math.sin(start.theta)
    dx, dy = end.x - start.x, end.y - start.y
    forward, left = c * dx + s * dy, -s * dx + c * dy
    moved_for = trace[stop - 1]["time"] - trace[first - 1]["time"]
    print(f"{model.value}: moved {forward:.4f} m forward, {left:.4f} m left in {moved_for:.3f} s")
    # commands were sent over [first_sent, last_sent]; the last one holds for the timeout
    expected_for = last_sent - first_sent + TIMEOUT_S
    assert expected_for - 3 * PERIOD_S <= moved_for <= expected_for + 3 * PERIOD_S
    assert 0.2 * moved_for - 0.03 <= forward <= 0.2 * moved_for + 1e-12
    assert left == pytest.approx(forward * vy / 0.2, abs=1e-12)


def test_base_stops_within_its_timeout_when_the_publisher_is_killed() -> None:
    with router_with_base(full_cli=True) as rig:
        states, alive = rig.states, rig.alive
        publisher = subprocess.Popen([sys.executable, "-c", PUBLISHER, endpoint(rig.port)])
        try:
            states.wait_for(lambda s: s["twist"]["linear_x"] == 0.2, 30.0)
            alive.wait_for((KEYS.service_alive, "PUT"), 5.0)
            killed_at = time.monotonic()
            os.kill(publisher.pid, signal.SIGKILL)
            publisher.wait(10)
        finally:
            if publisher.poll() is None:
                publisher.kill()
                publisher.wait()
        since = len(states.snapshot())
        stop = states.wait_for(lambda s: s["reason"] == "timeout", 5.0, since=since)
        calm = states.wait_for(lambda s: True, 5.0, since=stop + 10)
        alive.wait_for((KEYS.service_alive, "DELETE"), 5.0)
        trace = states.snapshot()
    stopped = trace[stop]
    print(
        f"kill -> stop {stopped['time'] - killed_at:.3f} s, last command -> stop "
        f"{stopped['time'] - stopped['command_time']:.3f} s (timeout {TIMEOUT_S} s)"
    )
    # never driven beyond command time + timeout
    assert all(s["time"] <= s["command_time"] + TIMEOUT_S + 1e-6 for s in trace if _moving(s))
    # the last command arrived just before the kill, the stop came within the timeout of it
    # (margins of a few periods: the machine is shared, a tick may come late)
    assert -0.05 <= killed_at - stopped["command_time"] <= 0.25
    assert stopped["time"] - stopped["command_time"] <= TIMEOUT_S + 3 * PERIOD_S
    assert stopped["time"] - killed_at <= TIMEOUT_S + 3 * PERIOD_S + 0.05
    assert all(not _moving(s) for s in trace[stop : calm + 1])
    assert _pose(trace[calm]) == _pose(stopped)


def test_malformed_and_non_finite_payloads_are_counted_and_ignored() -> None:
    malformed = [b"", b"\x00", b"not cdr", codec.CDR_LE_HEADER + bytes(10), bytes(range(256))]
    non_finite = [
        codec.CDR_LE_HEADER + struct.pack("<6d", math.nan, 0, 0, 0, 0, 0),
        codec.CDR_LE_HEADER + struct.pack("<6d", 0, math.inf, 0, 0, 0, 0),
        codec.CDR_LE_HEADER + struct.pack("<6d", 0, 0, 0, 0, 0, -math.inf),
    ]
    with router_with_base() as rig:
        states = rig.states
        raw = rig.session.declare_publisher(KEYS.cmd_vel)
        assert wait_for_matching(raw, 10.0)
        for payload in malformed + non_finite:
            raw.put(payload)
        counted = states.wait_for(
            lambda s: s["counts"]["malformed"] == 5 and s["counts"]["non_finite"] == 3, 10.0
        )
        quiet = states.wait_for(lambda s: True, 5.0, since=counted + 10)
        before = states.snapshot()[: quiet + 1]
        raw.put(codec.encode_twist(Twist2D(0.1, 0.0, 0.0)))  # still alive and listening
        states.wait_for(lambda s: s["twist"]["linear_x"] > 0, 5.0, since=quiet)
    assert all(not _moving(s) and s["reason"] == "no_command" for s in before)
    assert len({(s["base_pose"]["x"], s["base_pose"]["y"]) for s in before}) == 1
    assert before[quiet]["counts"] == {
        "received": 8,
        "accepted": 0,
        "malformed": 5,
        "non_finite": 3,
    }

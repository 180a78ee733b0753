"""``aural-servo router`` and ``aural-servo listen`` as a user runs them (subprocesses)."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest
from bus_helpers import endpoint, free_port

from service.bus import (
    BusConfig,
    SessionMode,
    StatusPublisher,
    TwistPublisher,
    TwistSubscriber,
    declare_liveliness,
    key_layout,
    open_session,
)
from service.messages import Twist2D

pytestmark = pytest.mark.zenoh


def _spawn(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "service", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_router_relays_between_two_clients_and_exits_on_sigterm() -> None:
    port = free_port()
    router = _spawn("router", "--listen", endpoint(port))
    try:
        client = BusConfig(connect=(endpoint(port),), connect_timeout_s=20.0)
        with (
            open_session(client) as a,
            open_session(client) as b,
            TwistSubscriber(b, client) as twists,
            TwistPublisher(a, client) as pub,
        ):
            assert pub.wait_for_matching(10.0)
            pub.publish(Twist2D(0.3, 0.0, -0.2))
            assert twists.wait_for(lambda c: c.accepted == 1, 5.0)
            got = twists.take()
        router.send_signal(signal.SIGTERM)
        out, err = router.communicate(timeout=20)
    finally:
        if router.poll() is None:
            router.kill()
            router.wait()
    assert got is not None and (got.linear_x, got.angular_z) == (0.3, -0.2)
    assert router.returncode == 0, err
    assert f"listening on ['{endpoint(port)}']" in out


def test_router_on_a_busy_port_is_one_line_and_exit_2() -> None:
    port = free_port()
    busy = BusConfig(mode=SessionMode.PEER, listen=(endpoint(port),), connect=())
    with open_session(busy):
        result = subprocess.run(
            [sys.executable, "-m", "service", "router", "--listen", endpoint(port)],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "cannot open the Zenoh session" in result.stderr


def test_listen_prints_decoded_twist_status_and_liveliness() -> None:
    port = free_port()
    listener = _spawn(
        "listen", "--mode", "peer", "--listen", endpoint(port), "--count", "2", "--duration", "60"
    )
    try:
        conf = BusConfig(mode=SessionMode.PEER, connect=(endpoint(port),), connect_timeout_s=20.0)
        with (
            open_session(conf) as session,
            TwistPublisher(session, conf) as twists,
            StatusPublisher(session, conf) as status,
        ):
            token = declare_liveliness(session, key_layout(conf).service_alive)
            assert twists.wait_for_matching(20.0) and status.wait_for_matching(5.0)
            twists.publish(Twist2D(0.25, 0.0, -0.5))
            status.publish({"rank": 3})
            out, err = listener.communicate(timeout=20)
            token.undeclare()
    finally:
        if listener.poll() is None:
            listener.kill()
            listener.wait()
    assert listener.returncode == 0, err
    assert "robot/cmd_vel: Twist vx=+0.2500 vy=+0.0000 wz=-0.5000" in out
    assert 'robot/status: {"schema":"aural_servo.status","version":1,"rank":3}' in out
    assert "alive PUT robot/alive/service" in out


def test_base_without_sim_is_one_line_and_exit_2() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "service", "base"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2
    assert (
        result.stderr.strip()
        == "aural-servo base: error: only the simulated base exists: use --sim"
    )


def test_bench_bus_prints_latency_for_every_variant() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "service", "bench", "bus", "--count", "50"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    rows = [line.split() for line in result.stdout.splitlines()[2:]]
    assert [r[0] for r in rows] == ["raw", "Twist", "TwistStamped", "rmw_zenoh"]
    for row in rows:
        received, sent = map(int, row[-1].split("/"))
        median_us = float(row[-6])
        assert sent == 50 and received >= 40 and 0 < median_us < 50_000


def test_listen_describes_each_type_by_its_key() -> None:
    from service.bus import TwistType, codec
    from service.cli.cmd_listen import describe
    from service.messages import Pose2D

    rmw = key_layout(BusConfig(ros_transport="rmw_zenoh"))
    twist = codec.encode_twist(Twist2D(0.1, 0.0, 0.2))
    stamped = codec.encode_twist(Twist2D(0.1, 0.0, 0.2), TwistType.TWIST_STAMPED, stamp_ns=7)
    odom = codec.encode_odometry(Pose2D(1.0, 2.0, 0.5), Twist2D(0.1, 0.0, 0.0))
    assert describe(rmw.cmd_vel, twist) == "Twist vx=+0.1000 vy=+0.0000 wz=+0.2000"
    assert describe("robot/cmd_vel", stamped).endswith("wz=+0.2000 stamp=7")
    assert describe(rmw.odom, odom).startswith("Odometry x=+1.0000 y=+2.0000 theta=+28.65deg")
    assert describe("robot/pose", codec.encode_pose_stamped(Pose2D(0, 0, 0))).startswith("Pose")
    assert describe("robot/cmd_vel", b"junk").startswith("malformed")
    assert describe("robot/other", b"\x01\x02") == "2 bytes 0102"


def test_listendefault_keys_never_overlap() -> None:
    from service.cli.cmd_listen import default_keys

    assert default_keys(BusConfig()) == ["robot/**"]
    assert default_keys(BusConfig(ros_transport="rmw_zenoh")) == ["robot/**", "0/robot/**"]
    assert default_keys(BusConfig(ros_transport="rmw_zenoh", namespace="")) == ["**"]

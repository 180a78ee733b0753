"""The runner in lockstep with a simulation clock, on real Zenoh sessions in one process:
commands in, CDR Odometry / PoseStamped and JSON state out, a liveliness token."""

from __future__ import annotations

import math
import threading

import pytest
import zenoh
from adapter_helpers import AliveWatcher, StateWatcher
from rosbags.typesys import Stores, get_typestore

from adapters.config import ClockMode, GovernorConfig, LimitsConfig, RunnerConfig, SimBaseConfig
from adapters.runner import AdapterRunner
from adapters.sim_base import SimBase
from service.bus import BusConfig, SessionMode, TwistPublisher, codec, key_layout, open_session
from service.bus.keys import ODOMETRY, POSE_STAMPED
from service.errors import ConfigError
from service.messages import Pose2D, Twist2D
from tests.helpers.net import endpoint, free_port

pytestmark = pytest.mark.zenoh
JAZZY = get_typestore(Stores.ROS2_JAZZY)
FAST = LimitsConfig(max_accel_linear_x=1e9, max_accel_linear_y=1e9, max_accel_angular_z=1e9)


class Latest:
    """Keeps the newest payload of a key."""

    def __init__(self) -> None:
        self.payload: bytes | None = None
        self.arrived = threading.Event()

    def __call__(self, sample: zenoh.Sample) -> None:
        self.payload = sample.payload.to_bytes()
        self.arrived.set()


def test_lockstep_runner_applies_commands_on_the_simulation_clock() -> None:
    port = free_port()
    service = BusConfig(mode=SessionMode.PEER, listen=(endpoint(port),), connect=())
    robot = BusConfig(mode=SessionMode.PEER, connect=(endpoint(port),))
    keys = key_layout(service)
    sim = SimBaseConfig(governor=GovernorConfig(command_timeout_s=0.5, limits=FAST))
    base = SimBase(sim, start=Pose2D(1.0, 1.0, math.pi / 2))
    states, alive, odom, pose = StateWatcher(), AliveWatcher(), Latest(), Latest()
    with open_session(service) as a, open_session(robot) as b:
        a.declare_subscriber(keys.base_state, states)
        a.declare_subscriber(keys.odom, odom)
        a.declare_subscriber(keys.pose, pose)
        a.liveliness().declare_subscriber(keys.alive_prefix + "/**", alive, history=True)
        runner = AdapterRunner(b, robot, base, RunnerConfig(name="sim1", clock=ClockMode.LOCKSTEP))
        with runner, TwistPublisher(a, service) as pub:
            alive.wait_for((keys.adapter_alive("sim1"), "PUT"), 5.0)
            assert pub.wait_for_matching(5.0)
            pub.publish(Twist2D(0.2, 0.0, 0.0))
            assert runner.subscriber.wait_for(lambda c: c.accepted == 1, 5.0)
            for k in range(1, 11):  # 1 s of simulation time in ten 0.1 s ticks, in lockstep
                runner.tick(0.1)  # with this observer: each state is seen before the next tick
                last = states.wait_for(lambda s, k=k: s["steps"] == k, 10.0)
            with pytest.raises(ConfigError):
                runner.run(threading.Event())
        alive.wait_for((keys.adapter_alive("sim1"), "DELETE"), 5.0)
    # the command, picked up at t = 0, holds for 0.5 s of simulation time: 5 ticks of 0.1 s
    assert base.pose.x == pytest.approx(1.0, abs=1e-12)
    assert base.pose.y == pytest.approx(1.1, abs=1e-12)
    state = states.snapshot()[last]
    assert state["reason"] == "timeout" and state["counts"]["accepted"] == 1
    assert state["base_pose"]["y"] == pytest.approx(1.1, abs=1e-12)
    assert odom.arrived.wait(5.0) and pose.arrived.wait(5.0)
    msg = JAZZY.deserialize_cdr(odom.payload, ODOMETRY)
    assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base_link")
    assert msg.pose.pose.position.y == pytest.approx(1.1, abs=1e-12)
    stamped = JAZZY.deserialize_cdr(pose.payload, POSE_STAMPED)
    assert codec.decode_pose_stamped(pose.payload)[0].theta == pytest.approx(math.pi / 2)
    assert stamped.pose.position.x == pytest.approx(1.0, abs=1e-12)

"""Every script of examples/ runs as its docstring shows, on a real Zenoh router on 127.0.0.1."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from service.bus import BusConfig, SessionMode, TwistPublisher, open_session
from service.demo import free_port
from service.messages import Twist2D

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def _run(args: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture
def router() -> Iterator[str]:
    """A Zenoh router on a free loopback port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(BusConfig(mode=SessionMode.ROUTER, listen=(endpoint,))):
        yield endpoint


@pytest.fixture
def twists(router: str) -> Iterator[Twist2D]:
    """Publishes one twist every 20 ms through the router while the test runs."""
    twist = Twist2D(0.2, 0.0, 0.5)
    bus = BusConfig(mode=SessionMode.CLIENT, connect=(router,))
    stop = threading.Event()
    with open_session(bus) as session, TwistPublisher(session, bus) as publisher:
        def publish() -> None:
            while not stop.wait(0.02):
                publisher.publish(twist)

        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        yield twist
        stop.set()
        thread.join(timeout=2)


@pytest.mark.zenoh
def test_subscribe_twist_prints_n_twists(router: str, twists: Twist2D, tmp_path: Path) -> None:
    script = EXAMPLES / "subscribe_twist.py"
    assert len(script.read_text().splitlines()) <= 20
    done = _run([str(script), router, "3", "10"], tmp_path, timeout=60)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    expected = (f"vx {twists.linear_x:+.3f} m/s  vy {twists.linear_y:+.3f} m/s  "
                f"wz {twists.angular_z:+.3f} rad/s")
    assert lines == [expected] * 3


@pytest.mark.zenoh
def test_subscribe_twist_gives_up_after_its_timeout(router: str, tmp_path: Path) -> None:
    done = _run([str(EXAMPLES / "subscribe_twist.py"), router, "1", "1"], tmp_path, timeout=60)
    assert done.returncode == 1
    assert done.stderr.strip() == "no twist within 1 s"


@pytest.mark.zenoh
def test_own_base_adapter_turns_twists_into_wheel_speeds(router: str, twists: Twist2D,
                                                          tmp_path: Path) -> None:
    done = _run([str(EXAMPLES / "own_base_adapter.py"), "--connect", router, "--duration", "3"],
                tmp_path, timeout=60)
    assert done.returncode == 0, done.stderr
    # track 0.3 m, wheel radius 0.05 m: wheel speeds (v -+ wz 0.15) / 0.05
    left, right = ((twists.linear_x + k * twists.angular_z * 0.15) / 0.05 for k in (-1, 1))
    assert f"wheels: left {left:+6.2f} rad/s  right {right:+6.2f} rad/s" in done.stdout
    x = float(re.search(r"odometry: x (\S+) m", done.stdout).group(1))
    assert 0.1 < x < 0.6  # about 2.5 s at 0.2 m/s along a 0.4 m-radius arc


@pytest.mark.slow
@pytest.mark.timeout(600)  # a fresh machine compiles the numba kernels in the first of these
def test_replay_plot_draws_tau_on_tau_star(tmp_path: Path) -> None:
    cli = ["-m", "service"]
    steps = [
        [*cli, "record", "--source", "sim", "--seconds", "9", "--absorption", "0.9",
         "--out", "rec.wav"],
        [*cli, "teach", "--config", "sim.toml", "--out", "home.json", "--sim-home", "2.0", "0.75",
         "-5", "--seconds", "2"],
        [str(EXAMPLES / "replay_plot.py"), "rec.wav", "home.json", "--out", "tau.png"],
    ]
    sim = _run([*cli, "config", "--example", "sim"], tmp_path)
    (tmp_path / "sim.toml").write_text(sim.stdout)
    for step in steps:
        done = _run(step, tmp_path)
        assert done.returncode == 0, done.stderr
    assert (tmp_path / "tau.png").stat().st_size > 10_000
    # recorded where it was taught: the last tau of each source is its tau* within 5 us
    pairs = re.findall(r"S\d ([+-][\d.]+) \(τ\* ([+-][\d.]+)\)", done.stdout)
    assert len(pairs) == 3
    assert all(abs(float(tau) - float(star)) < 5.0 for tau, star in pairs), done.stdout


@pytest.mark.slow
@pytest.mark.timeout(330)
def test_teach_and_home_reaches_the_home(tmp_path: Path) -> None:
    done = _run([str(EXAMPLES / "teach_and_home.py"), "--max-time", "20"], tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    found = re.search(r"home reached: final error ([\d.]+) cm, ([\d.]+)°", done.stdout)
    assert found and float(found.group(1)) < 5.0 and float(found.group(2)) < 2.0

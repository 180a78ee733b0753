"""The daemon (``python -m service run``, a real process) on a real Zenoh bus on 127.0.0.1:
killed with SIGKILL while the base moves, the base stops within its command timeout; the router
it is a client of, or the peer it links to, restarted under it: twists arrive again within 2 s."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from fault_helpers import (
    IDENTIFY_S,
    Recorder,
    render_start,
    write_home,
    write_wav,
)

from adapters.runner import AdapterRunner
from adapters.sim_base import SimBase
from service.bus import BusConfig, SessionMode, key_layout, open_session
from service.bus.subscriber import TwistSubscriber
from service.scene import DEFAULT_SCENE
from tests.helpers.bad_inputs import noise
from tests.helpers.cli import spawn_daemon, stop_daemon
from tests.helpers.net import endpoint, free_port

pytestmark = [pytest.mark.zenoh, pytest.mark.timeout(90)]

COMMAND_TIMEOUT_S = 0.5  # the simulated base's default (diff_drive_controller's too)
BASE_PERIOD_S = 1 / 50
RESUME_LIMIT_S = 2.0


def router_config(port: int) -> BusConfig:
    return BusConfig(mode=SessionMode.ROUTER, listen=(endpoint(port),), connect=())


def daemon_config(path: Path, wav: Path, port: int, mode: str = "client") -> Path:
    path.write_text(
        f'n_sources = 3\n[source]\ntype = "wav"\npath = "{wav}"\nrealtime = true\n'
        f"block_size = 512\n[identification]\nseconds_per_source = {IDENTIFY_S}\n"
        f'[bus]\nmode = "{mode}"\nlisten = []\nconnect = ["{endpoint(port)}"]\n'
        "connect_timeout_s = 30\n"
    )
    return path


@contextmanager
def running(proc) -> Iterator[None]:
    try:
        yield
    finally:
        stop_daemon(proc)


def test_sigkilled_daemon_leaves_the_base_stopped_within_its_timeout(tmp_path: Path) -> None:
    port = free_port()
    wav = write_wav(tmp_path / "start.wav", render_start(3 * IDENTIFY_S + 12.0))
    config = daemon_config(tmp_path / "daemon.toml", wav, port)
    home = write_home(tmp_path / "home.json")
    ticks = Recorder()
    alive = Recorder()
    stop = threading.Event()
    with open_session(router_config(port)) as session:
        keys = key_layout(BusConfig())
        watcher = session.liveliness().declare_subscriber(
            keys.service_alive, lambda s: alive(str(s.kind).rsplit(".", 1)[-1]), history=True
        )
        base = SimBase.at_mic_pose(DEFAULT_SCENE.start.to_pose(), start_time=time.monotonic())
        with AdapterRunner(session, BusConfig(), base) as runner:
            thread = threading.Thread(
                target=runner.run,
                args=(stop, lambda r: ticks((r.adapter.twist, r.adapter.pose))),
                daemon=True,
            )
            thread.start()
            daemon = spawn_daemon(config, home, tmp_path / "daemon.log")
            try:
                with running(daemon):

                    def moving(items: list) -> bool:
                        return sum(bool(np.any(t.as_array())) for _, (t, _) in items) > 25

                    def stopped(items: list) -> bool:
                        t0, (twist, _) = items[-1]
                        return t0 > killed and not np.any(twist.as_array())

                    log = tmp_path / "daemon.log"
                    assert ticks.wait_for(moving, 40), log.read_text()[-2000:]
                    os.kill(daemon.pid, signal.SIGKILL)  # ours, by pid
                    killed = time.monotonic()
                    daemon.wait(10)
                    assert ticks.wait_for(stopped, 5)
                    stopped_at = ticks.snapshot()[-1][0]
                    deleted = lambda items: "DELETE" in [kind for _, kind in items]  # noqa: E731
                    assert alive.wait_for(deleted, 10), alive.snapshot()
                    gone = alive.snapshot()[-1][0]
                    after = ticks.snapshot()[-1][0]
                    assert ticks.wait_for(lambda items: items[-1][0] > after + 0.2, 5)
            finally:
                stop.set()
                thread.join(5)
                watcher.undeclare()
    history = ticks.snapshot()
    last_moving = max(t0 for t0, (t, _) in history if np.any(t.as_array()))
    delay = stopped_at - killed
    print(
        f"SIGKILL -> base stopped {delay * 1e3:.0f} ms (last motion "
        f"{(last_moving - killed) * 1e3:+.0f} ms; timeout {COMMAND_TIMEOUT_S * 1e3:.0f} ms); "
        "liveliness DELETE after "
        f"{(gone - killed) * 1e3:.0f} ms"
    )
    assert delay <= COMMAND_TIMEOUT_S + 2 * BASE_PERIOD_S, delay
    still = [p for t0, (_, p) in history if t0 >= stopped_at]
    assert len(still) > 5 and all(p == still[0] for p in still)  # and it stays put


class Restartable:
    """The session the daemon connects to, on a fixed loopback port, stopped and started by
    the test: a router (the daemon and an observer connect to it as clients) or a listening
    peer (the daemon, a peer, links to it directly; the twists are observed on it)."""

    def __init__(self, port: int, mode: SessionMode, received: Recorder) -> None:
        self.port, self.mode, self.received = port, mode, received
        self.config = BusConfig(mode=mode, listen=(endpoint(port),), connect=())
        self._stack: contextlib.ExitStack | None = None

    def start(self) -> float:
        self._stack = contextlib.ExitStack()
        session = self._stack.enter_context(open_session(self.config))
        if self.mode is SessionMode.PEER:
            self._stack.enter_context(TwistSubscriber(session, self.config, listener=self.received))
        return time.monotonic()

    def stop(self) -> float:
        if self._stack is not None:
            self._stack.close()  # every link to it goes down
            self._stack = None
        return time.monotonic()


def _first_after(received: Recorder, t: float, timeout: float) -> float | None:
    if not received.wait_for(lambda items: bool(items) and items[-1][0] > t, timeout):
        return None
    return next(t0 for t0, _ in received.snapshot() if t0 > t)


@pytest.mark.parametrize("mode", [SessionMode.ROUTER, SessionMode.PEER], ids=["router", "peer"])
def test_restarted_router_or_peer_traffic_resumes_within_2_s(
    mode: SessionMode, tmp_path: Path
) -> None:
    port = free_port()
    wav = write_wav(tmp_path / "noise.wav", noise(40.0))
    daemon_mode = "client" if mode is SessionMode.ROUTER else "peer"
    config = daemon_config(tmp_path / "daemon.toml", wav, port, daemon_mode)
    home = write_home(tmp_path / "home.json")
    received = Recorder()
    restartable = Restartable(port, mode, received)
    restartable.start()
    observer = BusConfig(connect=(endpoint(port),), connect_timeout_s=30)
    resumes = []
    daemon = spawn_daemon(config, home, tmp_path / "daemon.log")
    try:
        with contextlib.ExitStack() as stack:
            stack.enter_context(running(daemon))
            if mode is SessionMode.ROUTER:
                session = stack.enter_context(open_session(observer))
                stack.enter_context(TwistSubscriber(session, observer, listener=received))
            assert received.wait_for(lambda items: len(items) >= 10, 40)
            for _ in range(2):
                down = restartable.stop()
                assert _first_after(received, down + 0.05, 0.5) is None, "traffic while down"
                up = restartable.start()
                first = _first_after(received, up, 10)
                assert first is not None, "no twist within 10 s of the restart"
                resumes.append(first - up)
    finally:
        restartable.stop()
    print(f"{mode.value} restarted: twists resume {[round(r * 1e3) for r in resumes]} ms after it")
    assert max(resumes) <= RESUME_LIMIT_S, resumes

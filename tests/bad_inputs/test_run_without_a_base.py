"""``aural-servo run`` with no base on the bus: one warning line that says so, and it keeps
serving (a base may start later); with a base (here a twist subscriber), no such line."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from bad_input_helpers import noise, write_home, write_pcm16

from service.bus import BusConfig, SessionMode, TwistSubscriber, open_session

pytestmark = pytest.mark.zenoh

NO_BASE = "no base is alive on the bus"


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _messages_until(proc: subprocess.Popen[str], wanted: str, after: str | None = None) -> list:
    """The JSON log lines' messages up to the first ``wanted`` message (after ``after``'s,
    if given); the test's timeout fails a run that never logs it."""
    assert proc.stderr is not None
    messages: list[str] = []
    while True:
        line = proc.stderr.readline()
        assert line, f"run ended early: {messages}"
        messages.append(json.loads(line)["msg"])
        if messages[-1].startswith(wanted) and (after is None or any(
            m.startswith(after) for m in messages[:-1]
        )):
            return messages


@pytest.mark.parametrize("with_base", [False, True], ids=["no-base", "a-base"])
def test_run_says_once_that_no_base_is_alive_and_keeps_serving(
    tmp_path: Path, with_base: bool
) -> None:
    port = _free_port()
    wav = write_pcm16(tmp_path / "noise.wav", noise(60.0))
    config = tmp_path / "peer.toml"
    config.write_text(
        f'n_sources = 3\n[source]\ntype = "wav"\npath = "{wav}"\nrealtime = true\n'
        f'[bus]\nmode = "peer"\nlisten = ["tcp/127.0.0.1:{port}"]\nconnect = []\n'
    )
    home = write_home(tmp_path / "home.json")
    base_bus = BusConfig(
        mode=SessionMode.PEER, connect=(f"tcp/127.0.0.1:{port}",), connect_timeout_s=60.0
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "service", "run", "--config", str(config), "--home", str(home)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    try:
        if with_base:
            with open_session(base_bus) as session, TwistSubscriber(session, base_bus) as twists:
                assert twists.wait_for(lambda c: c.accepted > 0, 60.0)  # the daemon reached it
                # the first metrics line comes 5 s after serving starts, after the grace
                messages = _messages_until(proc, "metrics")
        else:  # the warning, then a metrics line: still serving
            messages = _messages_until(proc, "metrics", after=NO_BASE)
        assert proc.poll() is None
        proc.terminate()
        _, rest = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    warnings = [m for m in messages if m.startswith(NO_BASE)]
    assert len(warnings) == (0 if with_base else 1), messages
    assert NO_BASE not in rest and "Traceback" not in rest
    if not with_base:
        assert "aural-servo base --sim" in warnings[0]

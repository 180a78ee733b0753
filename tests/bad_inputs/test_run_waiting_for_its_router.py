"""``aural-servo run`` as a client whose router is not up: it says that it waits, and Ctrl-C or
SIGTERM end it at once (nothing was published yet; the daemon's own handlers, which only set an
event, are installed once the session is open)."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers.bad_inputs import noise, write_home, write_pcm16
from tests.helpers.net import free_port

pytestmark = pytest.mark.zenoh


def _bus_section(tmp_path: Path, via_zenoh_file: bool) -> str:
    """A client connecting where nothing listens: in the TOML, or in a Zenoh file that lets it
    wait 60 s (a single blocking zenoh.open would ignore the signal for that long)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    if not via_zenoh_file:
        return f'[bus]\nmode = "client"\nconnect = ["{endpoint}"]\n'
    zenoh_file = tmp_path / "client.json5"
    zenoh_file.write_text(
        '{ mode: "client", connect: { endpoints: ["' + endpoint + '"], timeout_ms: 60000 },'
        " scouting: { multicast: { enabled: false } } }"
    )
    return f'[bus]\nzenoh_config_file = "{zenoh_file}"\n'


@pytest.mark.parametrize("via_zenoh_file", [False, True])
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, -15)])
def test_run_says_it_waits_for_its_router_and_stops_on_a_signal(
    tmp_path: Path, signum: signal.Signals, code: int, via_zenoh_file: bool
) -> None:
    wav = write_pcm16(tmp_path / "noise.wav", noise(1.0))
    config = tmp_path / "client.toml"
    config.write_text(
        f'n_sources = 3\n[source]\ntype = "wav"\npath = "{wav}"\nrealtime = true\n'
        + _bus_section(tmp_path, via_zenoh_file)
    )
    home = write_home(tmp_path / "home.json")
    proc = subprocess.Popen(
        [sys.executable, "-m", "service", "run", "--config", str(config), "--home", str(home)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()  # blocks until the first log line (the timeout fails it)
        assert "waiting for the Zenoh router at tcp/127.0.0.1:" in line, line
        assert "aural-servo router" in line
        proc.send_signal(signum)
        assert proc.wait(timeout=10) == code
        assert "Traceback" not in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

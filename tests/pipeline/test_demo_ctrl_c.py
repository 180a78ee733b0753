"""Ctrl-C during ``aural-servo demo`` ends it with one line on stderr and exit 130, never a
traceback, whatever it was doing: importing the commands, teaching (compiled kernels loaded),
starting the router, base and daemon, or homing. A real ``python -m service demo``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.zenoh

# when SIGINT comes: seconds after the start (imports and teaching, depending on the load),
# or once a line starting with this text is printed
MOMENTS: list[float | str] = [1.0, 3.0, "taught the home", "t="]


@pytest.mark.timeout(200)
@pytest.mark.parametrize("moment", MOMENTS, ids=["1s", "3s", "taught", "homing"])
def test_ctrl_c_during_demo_is_one_line_and_exit_130(moment: float | str, tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "service", "demo", "--max-time", "60", "--out", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},  # its progress lines as they come
    )
    try:
        assert proc.stdout is not None
        if isinstance(moment, float):
            time.sleep(moment)  # the moment under test, not a wait for something
        else:
            while not (line := proc.stdout.readline()).startswith(moment):
                assert line, f"demo ended before printing {moment!r}"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert "Traceback" not in err, err
    # 130, or ended by the SIGINT itself once its line is out: a shell reports both as 130
    assert proc.returncode in (130, -signal.SIGINT), (proc.returncode, err)
    assert err.count("\n") == 1 and err.endswith(": interrupted\n"), err
    assert err.startswith("aural-servo"), err

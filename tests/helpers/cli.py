"""The ``aural-servo`` command line run for real, as ``python -m service`` in a subprocess."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def aural(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    """``aural-servo *args`` with its output captured as text; a hang fails after ``timeout``
    [s] (subprocess.TimeoutExpired)."""
    return subprocess.run([sys.executable, "-m", "service", *args], capture_output=True,
                          text=True, timeout=timeout)


def spawn_daemon(config: Path, home: Path, log: Path) -> subprocess.Popen[bytes]:
    """``python -m service run`` with its logs in ``log`` (a pipe nobody reads could fill)."""
    with log.open("wb") as err:
        return subprocess.Popen(
            [sys.executable, "-m", "service", "run", "--config", str(config), "--home", str(home)],
            stdout=subprocess.DEVNULL,
            stderr=err,
        )


def stop_daemon(proc: subprocess.Popen[bytes], timeout: float = 20.0) -> None:
    """SIGTERM (ours, by pid), then SIGKILL if it does not exit."""
    if proc.poll() is None:
        proc.terminate()
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()

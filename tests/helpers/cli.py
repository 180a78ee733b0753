"""The ``aural-servo`` command line run for real, as ``python -m service`` in a subprocess."""

from __future__ import annotations

import subprocess
import sys


def aural(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    """``aural-servo *args`` with its output captured as text; a hang fails after ``timeout``
    [s] (subprocess.TimeoutExpired)."""
    return subprocess.run([sys.executable, "-m", "service", *args], capture_output=True,
                          text=True, timeout=timeout)

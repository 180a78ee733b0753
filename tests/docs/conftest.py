from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def shell_env() -> dict[str, str]:
    """The environment a user has after the README's install: this interpreter's
    ``aural-servo`` first on PATH, this checkout importable, no overrides of ours."""
    env = {k: v for k, v in os.environ.items() if not k.upper().startswith("AURAL_SERVO__")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = f"{ROOT}{os.pathsep}{env.get('PYTHONPATH', '')}".rstrip(os.pathsep)
    return env

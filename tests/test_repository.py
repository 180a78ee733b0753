"""The repository keeps its promises: CI runs the README's test command verbatim, and vulture
finds no dead code."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def readme_bash_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return [b.strip() for b in re.findall(r"```bash\n(.*?)```", text, flags=re.S)]


def test_ci_runs_the_readme_test_command_verbatim() -> None:
    test_commands = [b for b in readme_bash_blocks() if "pytest" in b]
    assert len(test_commands) == 1
    ci_lines = (ROOT / ".ci" / "run").read_text().splitlines()
    assert test_commands[0] in ci_lines


def test_readme_main_job_command_exists() -> None:
    blocks = readme_bash_blocks()
    assert any("aural-servo" in b and "pytest" not in b for b in blocks)


def test_vulture_finds_no_dead_code() -> None:
    """At 80 % confidence over service/ and adapters/ (pyproject's [tool.vulture]: paths, and
    the parameter names that callers fix)."""
    out = subprocess.run([sys.executable, "-m", "vulture"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0 and out.stdout == "", out.stdout + out.stderr

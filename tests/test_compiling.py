"""A build that compiles says so in one line, once per process; one that loads its code from
numba's cache says nothing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

TOY = """
import numba

@numba.njit(cache=True)
def one_more(x):
    return x + 1

@numba.njit(cache=True)
def two_more(x):
    return x + 2
"""

# Two builds in one process, each compiling (or loading) one function.
BUILDS = """
import sys
sys.path.insert(0, sys.argv[1])
from service.compiling import compile_notice
import toy
with compile_notice():
    toy.one_more(1)
with compile_notice():
    toy.two_more(1)
"""


def run_builds(folder: Path, cache: Path) -> list[str]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    out = subprocess.run([sys.executable, "-c", BUILDS, str(folder)], capture_output=True,
                         text=True, timeout=120, env=env, check=True)
    return out.stderr.splitlines()


def test_a_compile_is_announced_once_and_a_cache_hit_not_at_all(tmp_path: Path) -> None:
    (tmp_path / "toy.py").write_text(TOY)
    cache = tmp_path / "cache"
    first = run_builds(tmp_path, cache)
    assert len(first) == 1, first  # two compiles, one line
    assert first[0].startswith("compiling the front-end, tracker and control law with numba")
    assert f"cached in {cache}" in first[0]
    assert any(cache.rglob("*.nbi"))  # numba did write its cache there
    assert run_builds(tmp_path, cache) == []  # both loaded from the cache: silent

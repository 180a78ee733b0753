"""Every shell and Python block of README.md runs as printed (or is skipped with its reason)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.docs.conftest import ROOT
from tests.docs.readme_blocks import Block, after_install, blocks
from tests.sources.alsa_harness import HAVE_PORTAUDIO, NO_PORTAUDIO_REASON

README_BLOCKS = blocks(ROOT / "README.md")


def _serves(block: Block) -> bool:
    """A block that serves in real time: the demo, or processes bounded by ``--duration``."""
    return "aural-servo demo" in block.text or "--duration" in block.text


@pytest.fixture(scope="module")
def reader_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One folder for the whole README, as a reader's shell: a block uses the files that the
    blocks above it wrote (sim.toml, home.json)."""
    return tmp_path_factory.mktemp("readme")


def test_the_readme_is_short_and_every_block_has_a_fate() -> None:
    assert len((ROOT / "README.md").read_text().splitlines()) <= 250
    assert README_BLOCKS, "no blocks found"
    for block in README_BLOCKS:
        assert block.directive in ("", "skip", "needs", "installed"), block
        assert block.directive != "skip" or block.reason, f"line {block.line}: skip needs a reason"
        assert block.directive != "needs" or block.reason == "portaudio", block


@pytest.mark.zenoh
@pytest.mark.timeout(330)
@pytest.mark.parametrize("block", [
    # the demo and the walk-through serve in real time for tens of seconds
    pytest.param(b, id=f"line{b.line}", marks=[pytest.mark.slow] if _serves(b) else [])
    for b in README_BLOCKS
])
def test_readme_block_runs(block: Block, reader_folder: Path, shell_env: dict[str, str]) -> None:
    if block.directive == "skip":
        pytest.skip(block.reason)
    if block.directive == "needs" and not HAVE_PORTAUDIO:
        pytest.skip(NO_PORTAUDIO_REASON)
    text = block.text
    if block.directive == "installed":
        text = "\n".join(after_install(line) for line in text.splitlines() if line.strip())
    if block.language == "python":
        command = [sys.executable, "-c", text]
    else:
        command = ["bash", "-e", "-o", "pipefail", "-c", text]
    done = subprocess.run(command, cwd=reader_folder, env=shell_env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, (
        f"README.md line {block.line} exited {done.returncode}\n{done.stdout[-3000:]}"
        f"\n{done.stderr[-3000:]}"
    )
    assert done.stdout.strip(), "a README block prints something"

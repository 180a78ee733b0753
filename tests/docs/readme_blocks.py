"""The fenced shell and Python blocks of a markdown file, with the test directive before each.

A block may be preceded by ``<!-- readme-test: WHAT -->``:
- ``skip: REASON``: not run (hardware, or the test suite itself), the reason stated;
- ``needs: portaudio``: run where libportaudio2 is installed (as CI does), skipped elsewhere;
- ``installed: ...``: a fresh-machine line ``python3 -m venv .venv && ...install... && CMD``,
  whose CMD the test runs with this environment's ``aural-servo`` (installing is CI's job).
Without a directive the block is run as printed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

_FENCE = re.compile(r"^```(bash|sh|python)\n(.*?)^```", re.S | re.M)
_DIRECTIVE = re.compile(r"<!-- readme-test: (\w+)(?:: (.*?))? -->\s*$")


@dataclass(frozen=True)
class Block:
    language: str
    text: str
    line: int  # 1-based line of the opening fence
    directive: str  # "", "skip", "needs" or "installed"
    reason: str


def blocks(path: Path) -> list[Block]:
    text = path.read_text(encoding="utf-8")
    found = []
    for match in _FENCE.finditer(text):
        before = text[: match.start()].rstrip("\n").rsplit("\n", 1)[-1]
        directive = _DIRECTIVE.search(before)
        found.append(Block(
            language=match.group(1),
            text=match.group(2),
            line=text.count("\n", 0, match.start()) + 1,
            directive=directive.group(1) if directive else "",
            reason=(directive.group(2) or "") if directive else "",
        ))
    return found


def after_install(line: str) -> str:
    """The command a fresh-machine line runs once installed, for this environment."""
    command = line.strip().rsplit(" && ", 1)[-1]
    return command.replace(".venv/bin/", "", 1)

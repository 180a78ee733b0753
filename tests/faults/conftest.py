"""The fault tests reuse the ALSA harness (tests/sources), the room recordings (tests/pipeline)
and the home builder of the bad-input corpus (tests/bad_inputs): put them on the import path."""

from __future__ import annotations

import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
for folder in ("sources", "pipeline", "bad_inputs"):
    if str(TESTS / folder) not in sys.path:
        sys.path.insert(0, str(TESTS / folder))

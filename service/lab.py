"""The laboratory extra, ``pip install 'aural-servo[lab]'``: matplotlib, tqdm and rir-generator,
for the experiments, the benches that run campaigns or render foreign rooms, and the demo's
plot. A robot's install goes without it: no runtime module imports them
(tests/experiments/test_lab_extra.py)."""

from __future__ import annotations

import importlib.util

LAB_PACKAGES = ("matplotlib", "tqdm", "rir_generator")
INSTALL_LAB = "pip install 'aural-servo[lab]'"


def missing_lab() -> tuple[str, ...]:
    """The laboratory packages that cannot be imported here."""
    return tuple(name for name in LAB_PACKAGES if importlib.util.find_spec(name) is None)


def lab_refusal(command: str) -> str | None:
    """The one line a laboratory command prints instead of running without the extra (None:
    it is installed)."""
    missing = missing_lab()
    if not missing:
        return None
    return (f"aural-servo {command}: needs the laboratory extra ({', '.join(missing)} "
            f"{'is' if len(missing) == 1 else 'are'} not installed): {INSTALL_LAB}")

"""A first run compiles each per-hop function once: every caller passes one set of argument
types, so numba builds one specialisation of each (a constant flag, a ``*args`` passed on or
a strided view would each build another, at seconds of compile time apiece)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

# The compiled code a tracker and a law build, then hops of both: identification, tracking
# with a motion prior, and the law's command; with an empty cache every specialisation that
# any caller needs is compiled (a cache hit would hide the nested ones), then counted.
RUN = """
import importlib, json, sys
import numpy as np
from numba.core.registry import CPUDispatcher
from service.control.config import ControlConfig
from service.control.law import ServoLaw
from service.messages import AudioBlock
from service.tracking.config import TdoaConfig
from service.tracking.tracker import TdoaTracker

rate, rng = 16000, np.random.default_rng(0)
tracker = TdoaTracker(TdoaConfig(), n_sources=2, spacing=0.2, sample_rate=rate)
law = ServoLaw.for_home(ControlConfig(), [1e-4, -2e-4], 0.2 / 343.0)
first = 0
def push(seconds, prior=None):
    global first
    samples = (0.1 * rng.standard_normal((int(seconds * rate), 2))).astype(np.float32)
    tracker.push(AudioBlock(samples, first, rate, 0.0), prior)
    first += samples.shape[0]
for i in range(2):
    tracker.begin_identification(i)
    push(0.5)
    tracker.end_identification()
push(0.5, law.step([1.1e-4, -2.1e-4]).tau_rate)
counts = {}
for name in [m for m in sys.modules if m.startswith("service.")]:
    for key, value in vars(sys.modules[name]).items():
        if isinstance(value, CPUDispatcher) and value.__module__ == name:
            counts[f"{name}.{key}"] = len(value.signatures)
print(json.dumps(counts))
"""

# Compiled for both on purpose: the tracker's complex64 spectra and ``GccPhat.process``'s.
TWO_DTYPES = {"service.dsp.compiled.phat_average": 2}


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_every_per_hop_function_is_compiled_once(tmp_path: Path) -> None:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", RUN], capture_output=True, text=True,
                         timeout=600, env=env, check=True)
    counts = json.loads(out.stdout.splitlines()[-1])
    fused = counts["service.tracking.hop.pick_and_track"] + \
        counts["service.tracking.hop.average_and_track"]
    assert fused == 1  # the tracker's fused hop alone: the other is not built
    assert counts["service.tracking.hop.track_hop"] == 1
    assert counts["service.control.compiled.law_hop"] == 1
    twice = {name: n for name, n in counts.items() if n != TWO_DTYPES.get(name, 1) and n}
    assert twice == {}

"""Helpers of the bad-input corpus: the CLI in-process or as a subprocess, files built in the test.

``cli_inprocess`` calls ``service.cli.main`` (the console script's entry point) in this process:
an uncaught exception would surface as a test error, so "no traceback" is checked as strictly
as in a subprocess, at a fraction of the cost (a fresh interpreter spends ~2.5 s of CPU in
imports here). ``cli_subprocess`` runs ``python -m service`` for real; the corpus uses it for
one case per command and for cases that need a fresh PortAudio (an empty HOME).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf

from service.geometry import FieldModel, MicPair, ideal_tau
from service.home import HomeFile, save_home
from service.scene import DEFAULT_SCENE

RATE = 16000


@dataclass(frozen=True)
class CliResult:
    returncode: int
    stdout: str
    stderr: str


def cli_inprocess(*args: str) -> CliResult:
    """``aural-servo ARGS`` through ``service.cli.main`` in this process."""
    from service.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:  # argparse usage errors
            code = int(exc.code or 0)
    return CliResult(code, out.getvalue(), err.getvalue())


def cli_subprocess(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    """``python -m service ARGS`` started (not waited for): callers start several at once."""
    return subprocess.Popen(
        [sys.executable, "-m", "service", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, **(env or {})},
    )


def finish(proc: subprocess.Popen[str], timeout: float = 60.0) -> CliResult:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()  # ours, by pid
        out, err = proc.communicate()
        return CliResult(-9, out, err + "\n(timed out)")
    return CliResult(proc.returncode, out, err)


def run_all(commands: dict[str, tuple[str, ...]], at_once: int = 2) -> dict[str, CliResult]:
    """Each command line run as ``python -m service``, ``at_once`` at a time: their imports
    cost seconds of CPU each, and more at once than cores only makes each one slower."""
    results: dict[str, CliResult] = {}
    names = list(commands)
    for first in range(0, len(names), at_once):
        batch = {name: cli_subprocess(*commands[name]) for name in names[first : first + at_once]}
        results.update({name: finish(proc) for name, proc in batch.items()})
    return results


def assert_one_line_error(result: CliResult, command: str, *fragments: str) -> str:
    """Non-zero exit, no traceback, and stderr is exactly one line naming the command and
    containing every fragment (case-insensitive). Returns the line."""
    assert "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode != 0, result
    assert len(lines) == 1, lines
    line = lines[0]
    assert line.startswith(f"aural-servo {command}: error: "), line
    for fragment in fragments:
        assert fragment.lower() in line.lower(), (fragment, line)
    print(f"[exit {result.returncode}] {line}")  # shown with -s: the corpus of messages
    return line


# ---------------------------------------------------------------------------------- audio files
def noise(seconds: float, seed: int = 0, level: float = 0.1) -> np.ndarray:
    """(n, 2) float32 white noise [FS]."""
    rng = np.random.default_rng(seed)
    return (rng.standard_normal((round(seconds * RATE), 2)) * level).astype(np.float32)


def write_pcm16(path: Path, samples: np.ndarray, rate: int = RATE) -> Path:
    sf.write(path, samples, rate, subtype="PCM_16")
    return path


def patched(path: Path, source: Path, offset: int, fmt: str, value: int) -> Path:
    """Copy of ``source`` with ``value`` packed at byte ``offset`` (a RIFF header field)."""
    data = bytearray(source.read_bytes())
    struct.pack_into(fmt, data, offset, value)
    path.write_bytes(bytes(data))
    return path


def data_chunk_offset(path: Path) -> int:
    """Byte offset of the 'data' chunk id in a RIFF WAV."""
    offset = path.read_bytes().find(b"data")
    assert offset > 0
    return offset


# RIFF/WAVE canonical header: sample rate at byte 24, byte rate at 28.
SAMPLE_RATE_OFFSET = 24


# ---------------------------------------------------------------------------------- home files
def home_tau() -> tuple[float, ...]:
    """tau* [s] of the default scene's three sources at its home pose (near field, d = 0.2 m)."""
    tau = ideal_tau(
        DEFAULT_SCENE.home.to_pose(), DEFAULT_SCENE.source_array(), MicPair(0.2), FieldModel.NEAR
    )
    return tuple(float(t) for t in tau)


def write_home(path: Path, **update: object) -> Path:
    """A valid home file for the default scene, with fields replaced by ``update``."""
    tau = home_tau()
    home = HomeFile(
        created_utc="2026-12-13T00:00:00+00:00",
        spacing_m=0.2,
        speed_of_sound=343.0,
        sample_rate=RATE,
        tau_star_s=tau,
        tau_spread_s=(1e-6,) * len(tau),
        condition_number=10.6,
    )
    save_home(home, path)
    if update:
        raw = json.loads(path.read_text())
        raw.update(update)
        path.write_text(json.dumps(raw))
    return path


def wav_run_config(path: Path, wav: Path, extra: str = "") -> Path:
    """A daemon configuration reading ``wav`` with a bus that connects nowhere (a peer with no
    endpoint: opening it needs no router, and nothing listens)."""
    path.write_text(
        f'n_sources = 3\n[source]\ntype = "wav"\npath = "{wav}"\nrealtime = true\n'
        '[bus]\nmode = "peer"\nlisten = []\nconnect = []\n' + extra
    )
    return path

"""The TDOA bench's scenes: anechoic rooms render exact delays; a bad rate is one clear error."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pyroomacoustics as pra

from service.bench import tdoa_scenes as scenes

CENTRE = np.array([2.0, 1.5, 1.2])
SOURCE = np.array([[3.1, 0.7, 1.2]])
THETA = 1.3  # fractional delays 0.23 and 0.97 sample at 16 kHz: the filter errors differ


def _top_band_phase_error(rirs: list, tau: float, fs: int) -> float:
    """Largest |phase| [rad] of H2 H1* against the exact delay tau over 95-98 % of Nyquist."""
    n = 1 << 15
    h1, h2 = np.fft.rfft(rirs[0][0], n), np.fft.rfft(rirs[1][0], n)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    band = (f >= 0.95 * fs / 2) & (f <= 0.98 * fs / 2)
    residual = h2[band] * np.conj(h1[band]) * np.exp(2j * np.pi * f[band] * tau)
    return float(np.abs(np.angle(residual)).max())


def test_anechoic_rooms_render_the_exact_delay_up_to_the_band_edge() -> None:
    mics = scenes.mic_xyz(CENTRE, THETA)
    tau = float(scenes.true_taus(mics, SOURCE)[0])
    exact = _top_band_phase_error(scenes._room(0, mics, SOURCE).rir, tau, scenes.FS)
    room = pra.ShoeBox(list(scenes.ROOM), fs=scenes.FS, materials=pra.Material(1.0), max_order=0)
    room.add_source(SOURCE[0])
    room.add_microphone_array(mics)
    room.compute_rir()  # pyroomacoustics' own 81-tap filter
    short = _top_band_phase_error(room.rir, tau, scenes.FS)
    assert exact < 0.01, exact
    assert short > 0.03, short  # why the bench does not use it: the 1-source precision floor
    assert pra.constants.get("frac_delay_length") == 81  # the global is restored


def test_bench_tdoa_rejects_a_bad_sample_rate_in_one_line() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "service", "bench", "tdoa", "--sample-rate", "1000"],
        capture_output=True, text=True, timeout=120,
    )
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "--sample-rate" in out.stderr
    assert "Traceback" not in out.stderr

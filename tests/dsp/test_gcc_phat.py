"""GCC-PHAT front-end: known delays, sign convention, multi-peak, bad frames."""

import math

import numpy as np
import pytest

from service.dsp.config import GccPhatConfig, Weighting
from service.dsp.gcc_phat import FrameCheck, GccPhat, check_frame
from service.geometry import FieldModel, MicPair, ideal_tau
from service.messages import Pose2D

FS = 16000
MICS = MicPair(0.2)


def delayed_pair(taus: list[float], n: int, seed: int, snr_db: float = 20.0) -> np.ndarray:
    """(n, 2) float32: white sources, each reaching mic 2 ``tau`` [s] after mic 1, plus noise."""
    rng = np.random.default_rng(seed)
    big = 2 * n
    freqs = np.fft.rfftfreq(big, 1 / FS)
    out = np.zeros((big, 2))
    for tau in taus:
        spec = np.fft.rfft(rng.standard_normal(big))
        out[:, 0] += np.fft.irfft(spec, big)
        out[:, 1] += np.fft.irfft(spec * np.exp(-2j * np.pi * freqs * tau), big)
    out = out[n // 2 : n // 2 + n]
    out += rng.standard_normal(out.shape) * out.std() * 10 ** (-snr_db / 20)
    return (0.1 * out / out.std()).astype(np.float32)


@pytest.mark.parametrize("delay_samples", [0.0, 3.0, -5.0, 2.37, -7.81, 9.2])
def test_known_delay_within_two_microseconds(delay_samples: float) -> None:
    tau = delay_samples / FS
    gcc = GccPhat(GccPhatConfig(forgetting=0.0, min_forgetting=0.0), FS, MICS.max_tau)
    x = delayed_pair([tau], 2048 * 6, seed=int(100 + delay_samples * 10))
    for k in range(0, x.shape[0] - 2048 + 1, 2048):
        res = gcc.process(x[k : k + 2048])
        assert res.valid
        assert abs(res.taus[0] - tau) < 2e-6


def test_sign_follows_geometry_source_nearer_mic1_is_positive() -> None:
    # mic frame at the origin, x_M to the world x axis: mic 1 at (+0.1, 0); source to the +x side
    pose = Pose2D(0.0, 0.0, 0.0)
    tau = float(ideal_tau(pose, [[1.5, 0.6]], MICS, FieldModel.NEAR)[0])
    assert tau > 0
    x = delayed_pair([tau], 2048, seed=3)  # mic 2 hears it tau later
    res = GccPhat(GccPhatConfig(), FS, MICS.max_tau).process(x)
    assert res.taus[0] > 0 and abs(res.taus[0] - tau) < 2e-6
    swapped = np.ascontiguousarray(x[:, ::-1])
    res = GccPhat(GccPhatConfig(), FS, MICS.max_tau).process(swapped)
    assert abs(res.taus[0] + tau) < 2e-6


def test_three_sources_give_three_highest_peaks() -> None:
    taus = [-400e-6, 50e-6, 380e-6]
    gcc = GccPhat(GccPhatConfig(), FS, MICS.max_tau)
    x = delayed_pair(taus, 2048 * 8, seed=7)
    for k in range(0, x.shape[0] - 2048 + 1, 512):
        res = gcc.process(x[k : k + 2048])
    found = np.sort(res.taus[:3])
    assert np.all(np.abs(found - np.array(taus)) < 10e-6)
    assert np.all(np.abs(res.taus) <= MICS.max_tau + 1.5 / FS + 1e-12)


@pytest.mark.parametrize("weighting", [Weighting.PHAT, Weighting.NONLIN])
def test_a_warm_up_recomputes_the_last_hop_and_changes_nothing(weighting: Weighting) -> None:
    taus = [-400e-6, 50e-6, 380e-6]
    x = delayed_pair(taus, 2048 * 4, seed=11)
    cfg = GccPhatConfig(weighting=weighting)
    gcc, twin = GccPhat(cfg, FS, MICS.max_tau), GccPhat(cfg, FS, MICS.max_tau)
    assert gcc.warm() is None  # no hop yet
    for k in range(0, x.shape[0] - 2048 + 1, 512):
        last = gcc.process(x[k : k + 2048])
        warm = gcc.warm()
        assert warm is not None
        np.testing.assert_array_equal(warm.taus, last.taus)
        np.testing.assert_array_equal(warm.heights, last.heights)
        twin_result = twin.process(x[k : k + 2048])  # never warmed: the same hops
        np.testing.assert_array_equal(twin_result.taus, last.taus)
        assert twin_result.lag_s == last.lag_s


def test_nonlin_weighting_finds_the_delay() -> None:
    tau = 4.4 / FS
    cfg = GccPhatConfig(weighting=Weighting.NONLIN, grid_step_samples=0.1)
    res = GccPhat(cfg, FS, MICS.max_tau).process(delayed_pair([tau], 2048, seed=5))
    assert abs(res.taus[0] - tau) < 3e-6


def test_band_limits_keep_only_the_band() -> None:
    gcc = GccPhat(GccPhatConfig(), FS, MICS.max_tau, band_hz=(1000.0, 3000.0))
    centres = gcc.band_centres_hz()
    assert centres.min() >= 1000 and centres.max() <= 3000


@pytest.mark.parametrize(
    ("spoil", "expected"),
    [
        ("nan", FrameCheck.NON_FINITE),
        ("inf", FrameCheck.NON_FINITE),
        ("silence", FrameCheck.SILENT),
        ("dc", FrameCheck.SILENT),
        ("clip", FrameCheck.CLIPPED),
    ],
)
def test_bad_frames_give_no_estimate(spoil: str, expected: FrameCheck) -> None:
    x = delayed_pair([1e-4], 2048, seed=9)
    if spoil == "nan":
        x[100, 0] = np.nan
    elif spoil == "inf":
        x[5, 1] = np.inf
    elif spoil == "silence":
        x[:] = 0.0
    elif spoil == "dc":
        x[:, 1] = 0.3
    else:
        x = np.clip(x * 30, -1, 1)
    cfg = GccPhatConfig()
    assert check_frame(x, cfg) is expected
    res = GccPhat(cfg, FS, MICS.max_tau).process(x)
    assert not res.valid and res.taus.size == 0 and math.isfinite(res.lag_s)


def test_joint_refinement_removes_the_mutual_sidelobe_bias() -> None:
    taus = np.array([-120e-6, 40e-6, 200e-6])  # 2.6 samples apart: lobes pull on each other
    gcc = GccPhat(GccPhatConfig(), FS, MICS.max_tau)
    x = delayed_pair(list(taus), 2048 * 12, seed=11, snr_db=30.0)
    for k in range(0, x.shape[0] - 2048 + 1, 512):
        res = gcc.process(x[k : k + 2048])
    raw = np.sort(res.taus[:3])
    order = np.argsort(res.taus[:3])
    refined, amps = gcc.deflate(res.taus[:3][order], res.heights[:3][order])
    raw_err = np.abs(raw - taus).max()
    assert raw_err > 2e-6  # the bias is real
    assert np.abs(refined - taus).max() < raw_err / 2
    assert np.all(amps > 0)


def _weighted_pair(taus: list[float], gains: list[float], n: int, seed: int) -> np.ndarray:
    """(n, 2) float32: white sources of the given amplitude gains and delays, 30 dB noise."""
    rng = np.random.default_rng(seed)
    big = 2 * n
    freqs = np.fft.rfftfreq(big, 1 / FS)
    out = np.zeros((big, 2))
    for tau, gain in zip(taus, gains, strict=True):
        spec = gain * np.fft.rfft(rng.standard_normal(big))
        out[:, 0] += np.fft.irfft(spec, big)
        out[:, 1] += np.fft.irfft(spec * np.exp(-2j * np.pi * freqs * tau), big)
    out = out[n // 2 : n // 2 + n]
    out += rng.standard_normal(out.shape) * out.std() * 10 ** (-30 / 20)
    return (0.1 * out / out.std()).astype(np.float32)


def test_clean_removes_the_sidelobes_that_outrank_a_weak_source() -> None:
    """A source 4x quieter in amplitude (16x in power, like 0.6 m vs 2.3 m away) peaks at ~1/15
    of the loud one, below the loud one's sidelobes (~0.12). Plain picking returns those
    sidelobes ranked above it (so a tracker must ignore low peaks); CLEAN (each found peak's
    lobe removed before the next is picked) returns only the two sources."""
    loud, weak = 4.3 / FS, -7.9 / FS  # 269 us and -494 us
    x = _weighted_pair([loud, weak], [1.0, 0.25], 2048 * 8, seed=3)
    results = {}
    for clean in (False, True):
        gcc = GccPhat(GccPhatConfig(clean_sidelobes=clean), FS, MICS.max_tau)
        for k in range(0, x.shape[0] - 2048 + 1, 512):
            res = gcc.process(x[k : k + 2048])
        assert res.cleaned is clean
        assert abs(res.taus[0] - loud) < 2e-6
        results[clean] = res
    plain = results[False].taus
    near_weak = int(np.argmin(np.abs(plain - weak)))
    sidelobes = [t for t in plain[:near_weak] if min(abs(t - loud), abs(t - weak)) > 60e-6]
    assert len(sidelobes) >= 3, plain  # the sidelobes outrank the weak source
    cleaned = results[True].taus
    assert cleaned.size == 2, cleaned
    # the weak lag is refined on the original curve, where the loud source's lobe tail
    # bends it: within a grid step (15.6 us); the joint refinement then removes that bias
    assert abs(cleaned[1] - weak) < 15.6e-6
    refined, _ = GccPhat(GccPhatConfig(), FS, MICS.max_tau).deflate(cleaned, results[True].heights)
    assert abs(refined[0] - loud) < 1e-6
    assert abs(refined[1] - weak) < 2e-6

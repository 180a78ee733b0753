"""The compiled tracking hop against the Python reference (``tests.reference.tracking``).

Tolerances: tau within 0.1 us, its std within 1 ns, confidence within 1e-9, states equal; on
the streamed scenes, the true source nearest each track (its identity) equal too.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from service.dsp.config import GccPhatConfig
from service.dsp.gcc_phat import FrameCheck, GccPhat, GccResult
from service.messages import AudioBlock, SourceTdoa, TrackState
from service.tracking import Identity, SourceIdentity, TdoaConfig, TdoaTracker, TrackerConfig
from service.tracking.hop import identification_hop, track_hop
from service.tracking.tracks import N_COLUMNS, STATES, parameters
from tests.reference import tracking as ref

FS = 16000
D = 0.2
REACH = D / 343.0 + 6.0 / FS
MIN_SEPARATION_S = 2.0 / FS
TAU_TOL, STD_TOL, CONF_TOL = 1e-7, 1e-9, 1e-9


def _rows(tracks: list[ref.Track]) -> np.ndarray:
    out = np.zeros((len(tracks), N_COLUMNS))
    for row, t in zip(out, tracks, strict=True):
        row[:] = (t.tau, t.bias, t.p00, t.p01, t.p11, STATES.index(t.state), t.started,
                  t.coast_s, t.confidence)
    return out


def _random_tracks(rng: np.random.Generator, n: int, st: ref.Settings) -> list[ref.Track]:
    tracks = []
    for _ in range(n):
        t = ref.Track()
        if rng.random() < 0.85:
            ref.start(t, rng.uniform(-REACH, REACH), rng.uniform(2e-6, 3e-5), st)
            t.bias, t.p01 = rng.normal(0.0, 2e-4), rng.normal(0.0, 1e-10)
            t.coast_s = rng.choice([0.0, rng.uniform(0.0, 4.0)])
            t.confidence = rng.uniform(0.0, 1.0)
        t.state = rng.choice(list(TrackState))
        tracks.append(t)
    return tracks


def _random_result(rng: np.random.Generator, tracks: list[ref.Track], n_bands: int,
                   lag_s: float, cleaned: bool) -> GccResult:
    k = int(rng.integers(0, 7))
    near = [t.tau + rng.normal(0.0, 15e-6) for t in tracks if rng.random() < 0.7]
    taus = np.array((near + list(rng.uniform(-REACH, REACH, k)))[: max(k, 1)])
    heights = np.sort(rng.uniform(0.0, 0.6, taus.size))[::-1].copy()
    check = FrameCheck.OK if rng.random() < 0.9 else FrameCheck.SILENT
    if check is not FrameCheck.OK or rng.random() < 0.05:
        taus, heights = np.zeros(0), np.zeros(0)
    bands = rng.uniform(-0.2, 1.0, (taus.size, n_bands))
    return GccResult(taus, heights, bands, np.zeros(n_bands), lag_s, check, cleaned)


def _random_rate(rng: np.random.Generator, n: int) -> np.ndarray:
    rate = rng.normal(0.0, 3e-4, n)
    rate[rng.random(n) < 0.3] = 0.0
    rate[rng.random(n) < 0.2] = np.nan
    return rate if rng.random() < 0.8 else np.full(n, np.nan)


def _assert_close(got: list[SourceTdoa], want: list[SourceTdoa]) -> None:
    for g, w in zip(got, want, strict=True):
        assert g.state is w.state
        assert abs(g.tau_s - w.tau_s) <= TAU_TOL
        assert abs(g.std_s - w.std_s) <= STD_TOL
        assert abs(g.confidence - w.confidence) <= CONF_TOL


def _messages(out: np.ndarray) -> list[SourceTdoa]:
    return [SourceTdoa(tau, std, conf, STATES[int(s)]) for tau, std, conf, s in out.tolist()]


@pytest.mark.parametrize("mode", ["shared", "joint", "banded", "identification"])
@pytest.mark.parametrize("n", [1, 3, 4])
def test_the_compiled_hop_follows_the_reference(n: int, mode: str) -> None:
    """Random tracks (live, coasting, lost, never started), peaks (near them, elsewhere,
    none, an invalid frame) and rates (given, 0, unknown), several hops in a row."""
    rng = np.random.default_rng(10 * n + len(mode))
    cfg = TrackerConfig()
    st = ref.Settings(cfg, REACH, MIN_SEPARATION_S)
    par = parameters(cfg, REACH, MIN_SEPARATION_S)
    gcc = GccPhat(GccPhatConfig(), FS, D / 343.0)
    joint_tables = tuple(gcc.joint_tables())
    banded, n_bands = mode == "banded", 4
    for trial in range(120):
        profiles = rng.uniform(0.0, 1.0, (n, n_bands)) if trial % 2 and not banded else None
        tracks = _random_tracks(rng, n, st)
        rows, out = _rows(tracks), np.zeros((n, 4))
        for _ in range(int(rng.integers(1, 6))):  # hops in a row: the state carries on
            dt = float(rng.choice([0.0, 0.032, rng.uniform(0.0, 0.1)]))
            lag_s, rate = rng.uniform(0.0, 0.3), _random_rate(rng, n)
            cleaned = bool(rng.random() < 0.5)  # one front-end configuration for every band
            results = [_random_result(rng, tracks, n_bands, lag_s, cleaned)
                       for _ in range(n if banded else 1)]
            if mode == "identification":
                index = int(rng.integers(0, n))
                r = results[0]
                want = ref.identification_hop(tracks, index, r, dt, st)
                identification_hop(rows, index, dt, r.valid, r.taus, r.heights, r.lag_s, par,
                                   out)
            else:
                joint = mode == "joint"
                want = ref.hop(tracks, results, dt, rate, st, profiles,
                               gcc.deflate if joint else None, banded)
                taus = np.concatenate([r.taus for r in results])
                heights = np.concatenate([r.heights for r in results])
                bands = np.concatenate([r.band_coherence for r in results])
                owner = np.repeat(np.arange(len(results)), [r.taus.size for r in results])
                track_hop(rows, dt, rate, all(r.valid for r in results), taus, heights, bands,
                          owner, banded, lag_s, results[0].cleaned,
                          profiles if profiles is not None else np.zeros((0, 1)), par, out,
                          joint, *joint_tables)
            _assert_close(_messages(out), want)


def _delayed(taus: tuple[float, ...], n: int, fs: int, seed: int) -> np.ndarray:
    """(n, 2) float32: independent white sources, mic 2 hearing source i taus[i] [s] later,
    delayed exactly in the frequency domain, plus 20 dB of independent noise."""
    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    out = np.zeros((n, 2))
    for tau in taus:
        spec = np.fft.rfft(rng.standard_normal(n))
        out[:, 0] += np.fft.irfft(spec, n)
        out[:, 1] += np.fft.irfft(spec * np.exp(-2j * np.pi * f * tau), n)
    out += rng.standard_normal(out.shape) * out.std() * 0.1
    return (0.1 * out / out.std()).astype(np.float32)


def _identity(taus: tuple[float, ...], gcc: GccPhat, fs: int) -> Identity:
    flat = tuple(1.0 for _ in range(gcc.n_bands))
    sources = tuple(SourceIdentity(tau, 2e-6, flat, 10) for tau in taus)
    return Identity(sources, tuple(gcc.band_centres_hz().tolist()), fs, D)


def _identities(sources: list[SourceTdoa] | tuple[SourceTdoa, ...],
                truth: np.ndarray) -> list[int]:
    """The true source (index into ``truth`` (n,) [s]) nearest each track's tau."""
    return [int(np.argmin(np.abs(truth - s.tau_s))) for s in sources]


def _compare_streams(cfg: TdoaConfig, fs: int, x: np.ndarray, taus: tuple[float, ...],
                     rate_of: Callable[[float], np.ndarray | None],
                     truth_of: Callable[[float], np.ndarray] | None = None) -> TdoaTracker:
    """The tracker's hops (their fused path) against the reference's, hop-sized blocks; with
    ``truth_of`` (the true taus (n,) [s] at a time [s]) the identities of the tracking hops
    are compared too."""
    tracker = TdoaTracker(cfg, len(taus), D, fs)
    identity = _identity(taus, tracker.front_end, fs)
    tracker.load_identity(identity)
    reference = ref.ReferenceTracker(cfg, identity, D / 343.0, fs)
    frame, hop = cfg.gcc.frame_length, cfg.gcc.hop
    compared, last = 0, None
    for end in range(frame, x.shape[0] + 1, hop):
        first = 0 if last is None else last
        rate = rate_of(end / fs)
        got = tracker.push(AudioBlock(x[first:end], first, fs, 0.0), rate)
        assert len(got) == 1
        dt = 0.0 if last is None else hop / fs
        want = reference.hop(x[end - frame : end], rate, dt)
        _assert_close(list(got[0].sources), want)
        if truth_of is not None:
            truth = truth_of(end / fs)
            assert _identities(got[0].sources, truth) == _identities(want, truth)
        compared, last = compared + 1, end
    assert compared > 20
    return tracker


SCENES = [  # (n sources, their bearings at t = 0 [deg], the array's turn rate [deg/s], seed)
    (1, (50.0,), 0.0, 31),
    (2, (50.0, -40.0), 0.0, 32),
    (3, (50.0, -10.0, 120.0), 0.0, 33),
    (1, (70.0,), 40.0, 34),
    (2, (20.0, -30.0), 40.0, 35),
    (3, (50.0, -10.0, 120.0), 40.0, 21),
]


@pytest.mark.parametrize(("n", "bearings", "turn", "seed"), SCENES)
def test_the_fused_hop_follows_the_reference_on_a_scene(mix, n: int, bearings: tuple[float, ...],
                                                        turn: float, seed: int) -> None:
    """16 kHz, the lag curve by the basis product (one compiled call a hop): 1-3 sources,
    the array still (commanded still) or turning with the motion given (rate hints, crossing
    and merged tracks), joint refinement; the identities equal at every hop."""
    omega, a = math.radians(turn), D / 343.0
    beta0 = [math.radians(b) for b in bearings]
    assert len(beta0) == n

    def truth_of(t: float) -> np.ndarray:
        return np.array([a * math.cos(b - omega * t) for b in beta0])

    def rate_of(t: float) -> np.ndarray:
        return np.array([a * omega * math.sin(b - omega * t) for b in beta0])

    if turn:
        sources = [(lambda t, b=b: a * np.cos(b - omega * t)) for b in beta0]
    else:
        sources = [float(tau) for tau in truth_of(0.0)]
    x = mix(sources, int(2.5 * FS), seed=seed)
    taus = tuple(truth_of(0.0).tolist())
    tracker = _compare_streams(TdoaConfig(), FS, x, taus, rate_of, truth_of)
    assert not tracker.front_end.curve_by_fft


@pytest.mark.parametrize("backend", ["auto", "scipy"])
def test_the_fused_hop_at_48_khz_follows_the_reference(backend: str) -> None:
    """48 kHz: the FFT lag curve where pyFFTW serves it (two compiled calls around it), the
    basis product with scipy's FFT; rates unknown, then the array commanded still."""
    fs, taus = 48000, (-380e-6, 60e-6, 420e-6)
    cfg = TdoaConfig(gcc=GccPhatConfig.for_sample_rate(fs, fft_backend=backend))
    x = _delayed(taus, int(1.5 * fs), fs, seed=3)

    def rate_of(t: float) -> np.ndarray | None:
        return None if t < 0.8 else np.zeros(len(taus))

    tracker = _compare_streams(cfg, fs, x, taus, rate_of, lambda t: np.array(taus))
    if backend == "scipy":
        assert not tracker.front_end.curve_by_fft

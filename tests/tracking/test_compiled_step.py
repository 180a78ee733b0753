"""The compiled tracking hop (``tracking.step``) is the Python one of ``tracks`` and
``association``, bit for bit, on random tracks, peaks and rates."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from service.dsp.gcc_phat import FrameCheck, GccResult
from service.messages import SourceTdoa, TrackState
from service.tracking.association import Pick, associate_identified, jointly_refined
from service.tracking.band_coded import predict_all, update_or_coast
from service.tracking.config import TrackerConfig
from service.tracking.step import CompiledStep
from service.tracking.tracks import Track, crowding, merged_and_heard

REACH = 6.5e-4
MIN_SEPARATION_S = 2.0 / 16000


class _Shifting:
    """A stand-in front-end whose joint refinement moves every peak by a fixed amount."""

    @staticmethod
    def deflate(taus: np.ndarray, heights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.clip(taus + 1.3e-6, -REACH, REACH), heights


def _python_hop(tracks: list[Track], result: GccResult, dt: float, rate: np.ndarray,
                cfg: TrackerConfig, profiles: np.ndarray | None, joint: bool
                ) -> list[SourceTdoa]:
    """The identified mode's hop as ``TdoaTracker`` did it in Python before ``step``."""
    known = np.isfinite(rate)
    u = np.where(known, rate, 0.0)
    ul, kl = u.tolist(), known.tolist()
    predict_all(tracks, dt, ul, kl, cfg)
    valid = result.valid
    picks: list[Pick | None] = [None] * len(tracks)
    if valid:
        picks = associate_identified(tracks, result, u, cfg, profiles, MIN_SEPARATION_S)
        if joint:
            picks = jointly_refined(picks, _Shifting())  # type: ignore[arg-type]
    crowd = crowding(tracks, cfg.interference_separation_s, cfg.interference_inflation)
    moving = [k and v != 0.0 for k, v in zip(kl, ul, strict=True)]
    merged = merged_and_heard(tracks, picks, result, cfg, moving) if valid else None
    confs = update_or_coast(tracks, picks, crowd, merged, valid, ul, cfg)
    return [t.message(c) for t, c in zip(tracks, confs, strict=True)]


def _random_tracks(rng: np.random.Generator, n: int) -> list[Track]:
    tracks = []
    for _ in range(n):
        t = Track(reach=REACH)
        if rng.random() < 0.85:
            t.start(rng.uniform(-REACH, REACH), rng.uniform(2e-6, 3e-5), 5e-5)
            t.rate_bias = rng.normal(0.0, 2e-4)
            t.p01 = rng.normal(0.0, 1e-10)
            t.coast_s = rng.choice([0.0, rng.uniform(0.0, 4.0)])
            t.confidence = rng.uniform(0.0, 1.0)
        t.state = rng.choice(list(TrackState))
        tracks.append(t)
    return tracks


def _random_result(rng: np.random.Generator, tracks: list[Track], n_bands: int) -> GccResult:
    k = int(rng.integers(0, 7))
    near = [t.tau + rng.normal(0.0, 15e-6) for t in tracks if rng.random() < 0.7]
    taus = np.array((near + list(rng.uniform(-REACH, REACH, k)))[:max(k, 1)])
    heights = np.sort(rng.uniform(0.0, 0.6, taus.size))[::-1].copy()
    check = FrameCheck.OK if rng.random() < 0.9 else FrameCheck.SILENT
    if check is not FrameCheck.OK or rng.random() < 0.05:
        taus, heights = np.zeros(0), np.zeros(0)
    bands = rng.uniform(-0.2, 1.0, (taus.size, n_bands))
    return GccResult(taus, heights, bands, np.zeros(n_bands), rng.uniform(0.0, 0.3), check,
                     bool(rng.random() < 0.5))


def _random_rate(rng: np.random.Generator, n: int) -> np.ndarray:
    rate = rng.normal(0.0, 3e-4, n)
    rate[rng.random(n) < 0.3] = 0.0
    rate[rng.random(n) < 0.2] = np.nan
    return rate if rng.random() < 0.8 else np.full(n, np.nan)


def _fields(t: Track) -> tuple:
    return (t.tau, t.rate_bias, t.p00, t.p01, t.p11, t.state, t.started, t.coast_s,
            t.confidence)


@pytest.mark.parametrize("n", [1, 3, 4])
@pytest.mark.parametrize("joint", [False, True])
def test_compiled_hop_is_the_python_one_to_the_bit(n: int, joint: bool) -> None:
    rng = np.random.default_rng(100 * n + joint)
    cfg = TrackerConfig()
    for trial in range(300):
        profiles = rng.uniform(0.0, 1.0, (n, 4)) if trial % 2 else None
        tracks = _random_tracks(rng, n)
        reference = copy.deepcopy(tracks)
        step = CompiledStep(cfg, tracks, MIN_SEPARATION_S)
        for _ in range(int(rng.integers(1, 6))):  # hops in a row: the packed state carries on
            result = _random_result(rng, reference, 4)
            dt = float(rng.choice([0.0, 0.032, rng.uniform(0.0, 0.1)]))
            rate = _random_rate(rng, n)
            want = _python_hop(reference, result, dt, rate, cfg, profiles, joint)
            got = step.run(result, dt, rate, result.valid, profiles,
                           _Shifting.deflate if joint else None)
            assert [_bits(m) for m in got] == [_bits(m) for m in want]
        step.release()
        assert [_fields(t) for t in tracks] == [_fields(t) for t in reference]


def _bits(m: SourceTdoa) -> tuple:
    return (math.copysign(1.0, m.tau_s), m.tau_s.hex(), m.std_s.hex(), float(m.confidence).hex(),
            m.state)

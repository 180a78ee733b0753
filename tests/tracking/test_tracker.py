"""TdoaTracker end to end: identification, streaming equivalence, bad blocks, crossing sources."""

import copy
import itertools
import math

import numpy as np
import pytest

from service.errors import ConfigError
from service.messages import AudioBlock, TdoaTracks, TrackState
from service.tracking import (
    AssociationMode,
    IdentificationError,
    Identity,
    TdoaConfig,
    TdoaTracker,
    TrackerConfig,
)

FS = 16000
D = 0.2
A = D / 343.0
TAUS = (-380e-6, 60e-6, 420e-6)


def const(tau: float) -> float:
    return float(tau)


def push_all(tracker: TdoaTracker, x: np.ndarray, start: int, block: int = 512,
             rate=None) -> list[TdoaTracks]:
    out: list[TdoaTracks] = []
    for pos in range(0, x.shape[0], block):
        out += tracker.push(AudioBlock(x[pos : pos + block], start + pos, FS, 0.0), rate)
    return out


def identified(mix, taus=TAUS, seconds: float = 0.6, seed: int = 0):
    """A tracker after identification, the stream position, and the 'together' signal."""
    tracker = TdoaTracker(TdoaConfig(), len(taus), D, FS)
    n = int(seconds * FS)
    pos = 0
    for i, tau in enumerate(taus):
        tracker.begin_identification(i)
        push_all(tracker, mix([const(tau)], n, seed + i), pos)
        pos += n
        tracker.end_identification()
    together = mix([const(t) for t in taus], 2 * FS, seed + 10)
    return tracker, pos, together


def test_identification_then_tracking_keeps_every_source(mix) -> None:
    tracker, pos, together = identified(mix)
    np.testing.assert_allclose(tracker.identity_or_raise().taus(), TAUS, atol=3e-6)
    out = push_all(tracker, together, pos, rate=np.zeros(3))[8:]
    errors = np.array([o.taus() for o in out]) - np.array(TAUS)
    assert np.all(np.abs(errors) < 10e-6)
    assert all(s.state is TrackState.TRACKING for o in out for s in o.sources)
    assert all(0 < s.confidence <= 1 for o in out for s in o.sources)
    assert out[-1].time_s == pytest.approx(out[-1].sample_index / FS)


def test_ragged_random_blocks_equal_one_block(mix) -> None:
    x = mix([const(t) for t in TAUS], 3 * FS, seed=4)
    one = TdoaTracker(TdoaConfig(), 3, D, FS).push(AudioBlock(x, 1000, FS, 0.0))
    ragged = TdoaTracker(TdoaConfig(), 3, D, FS)
    rng = np.random.default_rng(5)
    got: list[TdoaTracks] = []
    pos = 0
    while pos < x.shape[0]:
        n = int(rng.integers(1, 1500))
        got += ragged.push(AudioBlock(x[pos : pos + n], 1000 + pos, FS, 0.0))
        pos += n
    assert len(got) == len(one) > 50
    for a, b in zip(one, got, strict=True):
        assert a.sample_index == b.sample_index
        assert a.sources == b.sources


@pytest.mark.parametrize("spoil", ["nan", "inf", "silence", "dc", "clip"])
def test_bad_block_gives_no_estimate_and_no_nan(mix, spoil: str) -> None:
    tracker, pos, together = identified(mix, seconds=0.4)
    bad = together.copy()
    lo = 256 + 512 * 30  # pos + lo falls on a hop boundary: whole hop segments are spoiled
    hi = lo + 2048
    if spoil == "nan":
        lo, hi = lo + 100, lo + 110
        bad[lo:hi] = np.nan
    elif spoil == "inf":
        lo, hi = lo + 7, lo + 8
        bad[lo, 0] = -np.inf
    elif spoil == "silence":
        bad[lo:hi] = 0.0
    elif spoil == "dc":
        bad[lo:hi] = 0.25
    else:
        bad[lo:hi] = np.clip(bad[lo:hi] * 50, -1, 1)
    out = push_all(tracker, bad, pos, rate=np.zeros(3))
    touched = [o for o in out if lo <= o.sample_index - pos < hi + 2047]  # windows holding it
    assert touched
    for o in out:
        for s in o.sources:
            assert all(math.isfinite(v) for v in (s.tau_s, s.std_s, s.confidence))
    for o in touched:
        assert all(s.confidence == 0.0 for s in o.sources)
    last = out[-1].taus()
    assert np.all(np.abs(last - np.array(TAUS)) < 10e-6)  # it recovers afterwards


@pytest.mark.parametrize("spoil", ["nan", "absurd"])
def test_a_bad_sample_in_the_first_window_is_judged_too(mix, spoil: str) -> None:
    # the first hop's window is frame_length samples of which only the last hop was judged
    # before: a NaN at sample 10 reached the averaging (it raised with fastmath, and had left
    # the average NaN for ever before that), and a finite sample of 1e19 made it infinite
    x = mix([const(TAUS[1])], 2 * FS, seed=3)
    x[10, 0] = np.nan if spoil == "nan" else 1e19
    tracker = TdoaTracker(TdoaConfig(), 1, D, FS)
    tracker.begin_identification(0)
    out = push_all(tracker, x, 0)
    tracker.end_identification()
    assert out[0].sources[0].confidence == 0.0  # the first window holds the bad sample
    assert all(math.isfinite(o.sources[0].tau_s) for o in out)
    assert tracker.identity_or_raise().taus()[0] == pytest.approx(TAUS[1], abs=3e-6)


def test_crossing_sources_keep_identity_when_motion_is_given(mix) -> None:
    omega = math.radians(40.0)  # the array rotates: beta_i(t) = beta_i(0) - omega t
    beta0 = (math.radians(50.0), math.radians(-10.0))
    n_id = int(0.5 * FS)
    t_move = 2 * n_id / FS

    def tau_fn(b0: float):
        return lambda t: A * np.cos(b0 - omega * np.maximum(t - t_move, 0.0))

    x = mix([tau_fn(b) for b in beta0], 2 * n_id + int(1.5 * FS), seed=21)
    tracker = TdoaTracker(TdoaConfig(), 2, D, FS)
    for i in range(2):  # each source alone, the array still
        tracker.begin_identification(i)
        alone = mix([tau_fn(beta0[i])], n_id, seed=30 + i)
        push_all(tracker, alone, i * n_id)
        tracker.end_identification()
    errors, crossed = [], False
    for pos in range(2 * n_id, x.shape[0], 512):
        t = (pos + 512) / FS
        rate = np.array([A * omega * math.sin(b - omega * max(t - t_move, 0)) for b in beta0])
        for o in tracker.push(AudioBlock(x[pos : pos + 512], pos, FS, 0.0), rate):
            truth = np.array([tau_fn(b)(np.array(o.time_s)) for b in beta0])
            crossed |= truth[0] > truth[1]
            if crossed:
                errors.append(o.taus() - truth)
    errors = np.abs(np.array(errors))
    assert len(errors) > 20  # the taus did cross during the run
    assert np.mean(errors[-20:] < 62.5e-6) > 0.95  # each track still on its own source


def test_identity_round_trips_as_plain_data(mix) -> None:
    tracker, _, together = identified(mix, seconds=0.4)
    data = tracker.identity_or_raise().to_dict()
    again = Identity.from_dict(data)
    assert again == tracker.identity
    fresh = TdoaTracker(TdoaConfig(), 3, D, FS)
    fresh.load_identity(data)
    out = push_all(fresh, together, 0, rate=np.zeros(3))[8:]
    assert np.all(np.abs(out[-1].taus() - np.array(TAUS)) < 10e-6)
    with pytest.raises(IdentificationError):
        Identity.from_dict({**data, "sources": [{"tau_s": 0.0}]})
    with pytest.raises(ConfigError):
        TdoaTracker(TdoaConfig(), 3, 0.1, FS).load_identity(data)


def test_identification_of_silence_is_an_error() -> None:
    tracker = TdoaTracker(TdoaConfig(), 1, D, FS)
    tracker.begin_identification(0)
    tracker.push(AudioBlock(np.zeros((8000, 2), np.float32), 0, FS, 0.0))
    with pytest.raises(IdentificationError):
        tracker.end_identification()


def test_band_coded_sources_need_no_identification(mix) -> None:
    bands = ((200.0, 2500.0), (3500.0, 7500.0))
    cfg = TdoaConfig(tracker=TrackerConfig(mode=AssociationMode.BAND_CODED, source_bands_hz=bands))
    tracker = TdoaTracker(cfg, 2, D, FS)
    taus = (250e-6, 230e-6)  # closer than a sample: one GCC could not split them
    x = mix([const(t) for t in taus], 2 * FS, seed=8, colours=list(bands))
    out = push_all(tracker, x, 0)[10:]
    errors = np.array([o.taus() for o in out]) - np.array(taus)
    assert np.all(np.abs(errors) < 8e-6)


def test_a_silent_source_coasts_then_is_lost(mix) -> None:
    tracker, pos, _ = identified(mix, taus=TAUS[:2], seconds=0.4)
    alone = mix([const(TAUS[0])], 2 * FS, seed=40)  # source 1 stopped
    out = push_all(tracker, alone, pos, rate=np.zeros(2))
    states = [o.sources[1].state for o in out]
    assert TrackState.COASTING in states and states[-1] is TrackState.LOST
    assert out[-1].sources[1].confidence == 0.0
    assert math.isfinite(out[-1].sources[1].tau_s)
    assert out[-1].sources[0].state is TrackState.TRACKING


def test_misuse_raises_config_errors() -> None:
    tracker = TdoaTracker(TdoaConfig(), 2, D, FS)
    with pytest.raises(ConfigError):
        tracker.push(AudioBlock(np.zeros((10, 2), np.float32), 0, 8000, 0.0))
    with pytest.raises(ConfigError):
        tracker.push(AudioBlock(np.zeros((10, 2), np.float32), 0, FS, 0.0), np.zeros(3))
    with pytest.raises(ConfigError):
        tracker.end_identification()
    with pytest.raises(ConfigError):
        TdoaTracker(TdoaConfig(tracker=TrackerConfig(mode=AssociationMode.BAND_CODED)), 2, D, FS)


def test_a_gap_in_the_stream_is_silence_with_true_time_stamps(mix) -> None:
    tracker, pos, together = identified(mix, seconds=0.4)
    first = push_all(tracker, together[:FS], pos, rate=np.zeros(3))
    gap = 8000  # samples the source dropped
    after = push_all(tracker, together[FS:], pos + FS + gap, rate=np.zeros(3))
    stamps = [o.sample_index for o in first + after]
    assert all(b - a == 512 for a, b in itertools.pairwise(stamps))  # hops inside the gap too
    in_gap = [o for o in after if o.sample_index < pos + FS + gap + 2048]
    assert in_gap and all(s.confidence == 0.0 for o in in_gap for s in o.sources)
    assert np.all(np.abs(after[-1].taus() - np.array(TAUS)) < 10e-6)


def test_identify_runs_the_whole_protocol(mix) -> None:
    tracker = TdoaTracker(TdoaConfig(), 2, D, FS)
    n = int(0.4 * FS)
    blocks = [
        [AudioBlock(mix([const(tau)], n, 50 + i), i * n, FS, 0.0)] for i, tau in enumerate(TAUS[:2])
    ]
    identity = tracker.identify(blocks)
    np.testing.assert_allclose(identity.taus(), TAUS[:2], atol=3e-6)
    assert all(s.n_hops > 0 and len(s.band_power) == 16 for s in identity.sources)


def test_a_coasting_track_holds_still_when_the_array_is_commanded_still(mix) -> None:
    # the array turns with no motion given (the track learns the whole rate as its own), then
    # the audio goes silent: with the motion unknown the track coasts on that rate; told that
    # the array is still (tau_rate = 0: static sources, J_tau 0 = 0) it stays where it was
    omega, n_id, n_turn = math.radians(20.0), int(0.5 * FS), int(1.5 * FS)

    def tau_fn(t: np.ndarray) -> np.ndarray:
        return A * np.cos(math.radians(70.0) - omega * t)

    tracker = TdoaTracker(TdoaConfig(), 1, D, FS)
    tracker.begin_identification(0)
    push_all(tracker, mix([const(float(tau_fn(np.zeros(1))[0]))], n_id, seed=60), 0)
    tracker.end_identification()
    push_all(tracker, mix([tau_fn], n_turn, seed=61), n_id)
    rate = float(A * omega * math.sin(math.radians(70.0) - omega * n_turn / FS))
    unknown = copy.deepcopy(tracker)
    silence = np.zeros((int(0.5 * FS), 2), dtype=np.float32)
    still = push_all(tracker, silence, n_id + n_turn, rate=np.zeros(1))
    coasting = push_all(unknown, silence, n_id + n_turn)
    # the first hop's window still ends in the turn's audio; the next ones see only silence
    assert all(o.sources[0].state is TrackState.COASTING for o in still[1:] + coasting[1:])
    assert abs(still[-1].sources[0].tau_s - still[1].sources[0].tau_s) < 1e-9
    drift = coasting[-1].sources[0].tau_s - coasting[1].sources[0].tau_s
    assert drift == pytest.approx(rate * (len(coasting) - 2) * 512 / FS, rel=0.5)



def test_merged_tracks_of_a_still_array_are_lost_as_before(mix) -> None:
    """Two sources 40 us apart, the array commanded still (tau_rate 0): they would stay merged
    for good, so the tracks are lost after lost_after_s and only re-acquisition gets them
    out (kept coasting, Fig. 4 run 17 was held for its whole run)."""
    taus = (80e-6, 120e-6)
    tracker, pos, together = identified(mix, taus=taus, seconds=0.5, seed=60)
    out = push_all(tracker, together, pos, rate=np.zeros(2))
    late = [o for o in out if o.time_s - out[0].time_s > 1.5]
    assert late and any(s.state is TrackState.LOST for o in late for s in o.sources)


@pytest.mark.parametrize("clone", ["deepcopy", "pickle"])
def test_a_copied_tracker_tracks_as_the_original(mix, clone: str) -> None:
    """A deep copy or an unpickled copy, made mid-stream, gives the original's outputs to the
    bit on the same audio: its FFT buffers are made anew (FFTW plans cannot be copied), and
    every stage must window into the copy's own."""
    import pickle

    tracker, pos, together = identified(mix)
    half = together.shape[0] // 2
    push_all(tracker, together[:half], pos, rate=np.zeros(3))
    twin = copy.deepcopy(tracker) if clone == "deepcopy" else pickle.loads(pickle.dumps(tracker))
    rest, start = together[half:], pos + half
    want = push_all(tracker, rest, start, rate=np.zeros(3))
    got = push_all(twin, rest, start, rate=np.zeros(3))
    assert len(got) == len(want) > 10 and got == want
    assert all(s.state is TrackState.TRACKING for o in got[2:] for s in o.sources)

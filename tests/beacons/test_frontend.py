"""Beacon front-end: direct-path TDOA from matched filters, on signals built in the test from
known geometry (free field, optional image-like reflections), unsynchronised players."""

from __future__ import annotations

import numpy as np
import pytest

from service.beacons.codes import LoopedCode, beacon_code
from service.beacons.config import BeaconsConfig
from service.beacons.frontend import BeaconFrontEnd
from service.dsp.config import GccPhatConfig
from service.geometry import SPEED_OF_SOUND
from service.messages import AudioBlock, TrackState
from service.tracking.config import TdoaConfig
from service.tracking.phases import HopSegments

FS = 16000
D = 0.2
MICS = np.array([[D / 2, 0.0], [-D / 2, 0.0]])  # microphone 1 on +x
BEACONS = BeaconsConfig()
TDOA = TdoaConfig()
SOURCES = np.array([[1.5, 1.2], [-1.0, 2.0], [0.3, -1.8]])  # [m], around the pair


def true_tau(source: np.ndarray) -> float:
    """[s], positive when the source is nearer microphone 1."""
    r1, r2 = np.linalg.norm(MICS - source, axis=1)
    return float((r2 - r1) / SPEED_OF_SOUND)


def image_of(source: np.ndarray) -> np.ndarray:
    """A reflection's image: 1 m farther than the source, from 60 degrees further round
    (2.9 ms later, from another direction)."""
    turn = np.radians(60.0)
    rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    r = float(np.linalg.norm(source))
    return rotation @ source * (r + 1.0) / r


def heard(sources: np.ndarray, seconds: float, seed: int, reflection_gain: float = 0.0,
          noise_db: float = -30.0) -> np.ndarray:
    """(n, 2) microphones' signals: each source loops its code from a random phase with a
    clock up to 100 ppm off, heard along its direct path (gain 1/r) and, with
    ``reflection_gain``, from its image (``image_of``, gain reflection_gain / r), which arrives
    later but can be stronger; white noise ``noise_db`` below each mic's power."""
    rng = np.random.default_rng(seed)
    n = round(seconds * FS)
    t = np.arange(n, dtype=float)
    out = np.zeros((n, 2))
    for k, source in enumerate(sources):
        player = LoopedCode(beacon_code(k, BEACONS, FS), rng.uniform(), rng.uniform(-100, 100))
        images = [(source, 1.0)]
        if reflection_gain:
            images.append((image_of(source), reflection_gain))
        for position, gain in images:
            for m in range(2):
                r = float(np.linalg.norm(MICS[m] - position))
                out[:, m] += gain / r * player.at(t - r / SPEED_OF_SOUND * FS)
    power = np.mean(out**2, axis=0)
    out += rng.standard_normal((n, 2)) * np.sqrt(power) * 10 ** (noise_db / 20)
    return (0.2 * out / np.max(np.abs(out))).astype(np.float32)


def run(front: BeaconFrontEnd, audio: np.ndarray, block: int = 512) -> list:
    out = []
    for start in range(0, audio.shape[0], block):
        out += front.push(AudioBlock(audio[start:start + block], start, FS, 0.0))
    return out


def front_end(n_sources: int, beacons: BeaconsConfig = BEACONS) -> BeaconFrontEnd:
    return BeaconFrontEnd(beacons, TDOA, n_sources, D, FS)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_free_field_tdoa_of_every_beacon_within_ten_microseconds(seed: int) -> None:
    """Every error within 10 us, RMSE within 4 us: the other codes' cross-correlation, ~25 dB
    below each peak, is what limits it."""
    hops = run(front_end(3), heard(SOURCES, 2.0, seed))
    truth = [true_tau(s) for s in SOURCES]
    errors = np.array([t.taus() for t in hops[1:]]) - truth  # the first window may miss one
    assert np.max(np.abs(errors)) <= 10e-6
    assert np.sqrt(np.mean(errors**2)) <= 4e-6
    for tracks in hops[1:]:
        assert [s.state for s in tracks.sources] == [TrackState.TRACKING] * 3
        assert all(s.confidence > 0.3 for s in tracks.sources)  # trusted by the servo


def test_the_first_arrival_wins_over_a_stronger_later_reflection() -> None:
    """A reflection 6 dB above the direct path (gain 2): the strongest peak is the image's,
    the search back finds the direct path before it."""
    hops = run(front_end(3), heard(SOURCES, 2.0, 3, reflection_gain=2.0))
    truth = np.array([true_tau(s) for s in SOURCES])
    image_truth = np.array([true_tau(image_of(s)) for s in SOURCES])
    assert np.all(np.abs(truth - image_truth) > 3 / FS)  # the image is told apart
    right = [np.all(np.abs(t.taus() - truth) < 10e-6) for t in hops]
    assert np.mean(right) >= 0.95


def test_a_talker_alone_is_not_tracked() -> None:
    rng = np.random.default_rng(4)
    talk = rng.standard_normal((3 * FS, 2)).astype(np.float32) * 0.1
    talk[:, 1] = np.roll(talk[:, 0], 3)  # one coherent source, 3 samples of TDOA
    hops = run(front_end(3), talk)
    assert all(s.state is not TrackState.TRACKING for t in hops for s in t.sources)


def test_a_silent_beacon_is_lost_while_the_others_are_tracked() -> None:
    hops = run(front_end(3), heard(SOURCES[:2], 2.0, 5))
    assert all(t.sources[2].state is TrackState.LOST for t in hops)
    assert all(t.sources[0].state is TrackState.TRACKING for t in hops)


def test_ragged_blocks_give_the_same_hops_as_regular_ones() -> None:
    audio = heard(SOURCES, 1.5, 6)
    regular = run(front_end(3), audio, 512)
    front, ragged, start = front_end(3), [], 0
    rng = np.random.default_rng(7)
    while start < audio.shape[0]:
        n = int(rng.integers(1, 1500))
        ragged += front.push(AudioBlock(audio[start:start + n], start, FS, 0.0))
        start += n
    assert [t.sample_index for t in ragged] == [t.sample_index for t in regular]
    np.testing.assert_array_equal([t.taus() for t in ragged], [t.taus() for t in regular])


def test_hops_fall_on_the_tdoa_trackers_grid() -> None:
    """Hops end where the GCC-PHAT tracker's do, first + frame_length + k hop (here a GCC
    window shorter than the code period: from the first with a whole period buffered), and
    ``HopSegments.of`` cuts blocks on that grid."""
    tdoa = TdoaConfig(gcc=GccPhatConfig(frame_length=1024, hop=256))
    first = 100
    front = BeaconFrontEnd(BEACONS, tdoa, 3, D, FS)
    ends = [t.sample_index for t in front.push(AudioBlock(heard(SOURCES, 1.0, 8), first, FS,
                                                           0.0))]
    k0 = (BEACONS.period_samples - 1024) // 256
    assert ends == [first + 1024 + k * 256 - 1 for k in range(k0, k0 + len(ends))]
    segments = HopSegments.of(front)
    pieces = segments.cut(AudioBlock(np.zeros((3000, 2), np.float32), first, FS, 0.0))
    cuts = [p.first_sample + p.n_frames for p in pieces[:-1]]  # exclusive ends
    assert cuts and all((cut - first - 1024) % 256 == 0 for cut in cuts)


def test_coasting_moves_with_the_given_rate_until_lost() -> None:
    audio = heard(SOURCES, 1.0, 9)
    front = front_end(3)
    run(front, audio)
    silence = np.zeros((FS // 2, 2), dtype=np.float32)
    rate = np.array([1e-5, 0.0, 0.0])  # [s/s]
    hops = front.push(AudioBlock(silence, audio.shape[0], FS, 0.0), rate)
    silent = hops[BEACONS.period_samples // TDOA.gcc.hop:]  # windows of silence only
    coasting = [t.sources[0] for t in silent if t.sources[0].state is TrackState.COASTING]
    assert len(coasting) == len(silent)
    assert coasting and all(s.confidence == 0.0 for s in coasting)
    later = [s.tau_s for s in coasting]
    assert np.all(np.diff(later) == pytest.approx(1e-5 * TDOA.gcc.hop / FS))

"""``bench rooms``: its renderers put the direct path where the geometry says, its moving
rendering is plain convolution when nothing moves, its scoring counts losses as they happen,
and ``--quick`` runs end to end with sane figures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from service.bench import room_renderers as rr
from service.bench import room_scenes as rs
from service.bench.bench_rooms import BOTH_ROOMS, Hops, recoveries
from service.bench.tdoa_scenes import FS, TOLERANCE_S, C, D, mic_xyz, true_taus
from service.dsp.config import GccPhatConfig
from service.dsp.gcc_phat import GccPhat

CENTRE = np.array([2.1, 1.7, 0.4])
THETA = 0.7
SOURCE = np.array([[3.4, 2.6, 1.5]])


def _direct_tau(rirs: rr.Rirs) -> float:
    """tau [s] of the largest peak of the cross-correlation of h2 with h1, 64x interpolated."""
    n = 1 << 14
    h1, h2 = np.fft.rfft(rirs[0][0], n), np.fft.rfft(rirs[1][0], n)
    cc = np.fft.irfft(h2 * np.conj(h1), 64 * n)
    lag = int(np.argmax(np.abs(cc)))
    lag = lag - 64 * n if lag > 32 * n else lag
    return lag / (64 * FS)


@pytest.mark.parametrize("room", [rs.TUNING_ROOMS[0], rs.HELD_OUT_ROOMS[1]],
                         ids=lambda r: r.renderer.value)
def test_anechoic_rooms_put_the_direct_path_at_the_geometric_tau(room: rr.RoomShape) -> None:
    mics = mic_xyz(CENTRE, THETA)
    tau = float(true_taus(mics, SOURCE)[0])
    got = _direct_tau(rr.rirs(room, 0.0, mics, SOURCE, FS))
    assert abs(got - tau) < 2e-6, (got, tau)  # 2 us: the interpolation grid is 1 us


def test_a_still_array_rendered_block_by_block_is_plain_convolution() -> None:
    room = rs.TUNING_ROOMS[0]  # rir-generator: deterministic
    rng = np.random.default_rng(3)
    sig = rng.standard_normal((1, FS))
    mics = mic_xyz(CENTRE, THETA)
    still, _ = rr.render(room, 0.15, SOURCE, sig, lambda k: mics, (0, 0), FS)
    blocks, _ = rr.render(room, 0.15, SOURCE, sig, lambda k: mics, (2000, 12000), FS)
    assert np.max(np.abs(blocks - still)) < 1e-9 * np.max(np.abs(still))


def test_a_turning_array_is_heard_where_the_geometry_puts_it() -> None:
    room = rs.TUNING_ROOMS[0]
    rng = np.random.default_rng(5)
    n, omega = 3 * FS, 0.5  # 3 s turning at 0.5 rad/s: tau changes by up to ~4.7 samples/s
    sig = rng.standard_normal((1, n))

    def mics(k: float) -> np.ndarray:
        return mic_xyz(CENTRE, THETA + omega * min(k, n) / FS)

    wet, _ = rr.render(room, 0.0, SOURCE, sig, mics, (0, n), FS)
    gcc = GccPhat(GccPhatConfig(forgetting=0.0, min_forgetting=0.0), FS, D / C)  # one frame
    for end in range(4096, n, 4096):
        got = gcc.process(wet[:, end - 2048 : end].T.astype(np.float32)).taus[0]
        truth = true_taus(mics(end - 1024), SOURCE)[0]
        # a twentieth of a sample: a crossfade one render hop late is 0.3 sample off here
        assert abs(got - truth) < 0.05 / FS, (end, (got - truth) * FS)


def test_scenes_keep_their_sources_apart_and_turn_no_faster_than_the_issue_allows() -> None:
    scenes = list(rs.corpus("held-out", 1, (300,), 2.0, (2.0, 3.0), 4.0))
    again = list(rs.corpus("held-out", 1, (300,), 2.0, (2.0, 3.0), 4.0))
    assert [s.key() for s in scenes] == [s.key() for s in again]  # drawn from their seeds
    assert len({s.key() for s in scenes}) == len(scenes) == len(rs.HELD_OUT_ROOMS)
    for scene in scenes:
        t0, t1 = scene.motion_s
        for t in np.linspace(t0, t1, 41):
            assert np.min(np.diff(np.sort(scene.truth(t)))) >= 2 * TOLERANCE_S
            # 0.5 rad/s on d = 0.2 m plus 0.2 m/s of driving: under 6 samples/s
            assert np.max(np.abs(scene.tau_rate(t))) * FS < 6.0
        assert 0.3 <= scene.centre[2] <= 0.5
        assert all(0.8 <= s[2] <= 1.8 for s in scene.sources)
        assert np.ptp(scene.levels_db) <= 12.0


def test_a_loss_is_timed_from_its_first_wrong_hop_and_an_unmuting_from_the_mute_end() -> None:
    scene = next(iter(rs.corpus("tuning", 1, (0,), 2.0, (2.0, 3.0), 4.0)))
    who, start, length = scene.mute
    t = np.arange(7.0, scene.duration_s, 0.032)
    right = np.ones((t.size, 3), dtype=bool)
    audible = np.ones_like(right)
    audible[:, who] = (t <= start) | (t - 0.128 >= start + length)
    back = t >= start + length + 0.5  # the muted source is right 0.5 s after its mute ends
    right[:, who] = audible[:, who] & (back | (t <= start))
    other = (who + 1) % 3
    right[(t > 8.0) & (t < 8.3), other] = False  # a 0.3 s loss of another source
    right[t > 14.0, (who + 2) % 3] = False  # and one that never comes back
    hops = Hops(t, np.zeros(t.size, dtype=np.int64), audible, right, np.ones(right.shape),
                np.zeros((*right.shape, 0)))
    got = sorted(recoveries(scene, hops))
    assert len(got) == 3 and got[2] == np.inf
    assert abs(got[0] - 0.3) < 0.04 and abs(got[1] - 0.5) < 0.04


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_quick_bench_scores_perfect_rooms_high_and_counts_every_hop(tmp_path: Path) -> None:
    out = tmp_path / "rooms.json"
    run = subprocess.run(
        [sys.executable, "-m", "service", "bench", "rooms", "--quick", "--set", "tuning",
         "--cache", str(tmp_path / "cache"), "--json", str(out)],
        capture_output=True, text=True, timeout=280,
    )
    assert run.returncode == 0, run.stderr
    (result,) = json.loads(out.read_text())
    rows = result["rows"]
    assert {(r["rt60_ms"], r["prior"]) for r in rows} == {(0, True), (0, False), (150, True),
                                                          (150, False)}
    assert len({r["room"] for r in rows}) == 3  # two rooms, and both pooled
    for r in rows:
        assert r["hops"] > 100 and r["losses"] >= r["scenes"]  # the mute is a loss
        for method in ("tracker_pct", "plain_pct"):
            assert all(0.0 <= v <= 100.0 for v in r[method].values()), r
        if r["rt60_ms"] == 0 and r["prior"]:
            # anechoic, static, right after identification: the tracker has it right
            assert r["tracker_pct"]["static"] >= 90.0, r
    for key, prior in (("prior", True), ("no_prior", False)):
        table = result["reliability"][key]
        assert sum(b["count"] for b in table) == sum(
            r["source_hops"] for r in rows if r["prior"] is prior and r["room"] == BOTH_ROOMS)
    assert "set tuning" in run.stdout and "reliability" in run.stdout

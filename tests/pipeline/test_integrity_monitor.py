"""The integrity monitor's three tests on hop messages built here with known statistics."""

from __future__ import annotations

import numpy as np
import pytest

from service.messages import SourceTdoa, TdoaTracks, TrackState
from service.pipeline.integrity import (
    INNOVATION,
    MOTION,
    REACQUIRED,
    SIGNATURE,
    IntegrityConfig,
    IntegrityMonitor,
)

HOP_S = 0.032
# J_tau at a home with three sources (s per m, s per m, s per rad): rank 3
JACOBIAN = np.array([[1.2e-3, -0.9e-3, 0.4e-3], [-0.5e-3, 1.5e-3, -0.2e-3],
                     [0.3e-3, 0.2e-3, 1.1e-3]])
TRACKING = TrackState.TRACKING


def hop(k: int, taus, nis=(0.5, 0.5, 0.5), mismatch=(-1.0, -1.0, -1.0), std=3e-6,
        states=(TRACKING,) * 3, confidence=(0.9, 0.9, 0.9)) -> TdoaTracks:
    sources = tuple(SourceTdoa(float(t), std, c, s, float(v), float(m))
                    for t, v, m, s, c in zip(taus, nis, mismatch, states, confidence,
                                             strict=True))
    return TdoaTracks(int(k * 512), k * HOP_S, sources)


def run(monitor: IntegrityMonitor, hops, rate=None, u=None) -> list:
    return [monitor.check(h, rate, u) for h in hops]


def test_one_outlier_hop_does_not_trip_the_innovation_test_and_a_run_of_them_does() -> None:
    cfg = IntegrityConfig()
    monitor = IntegrityMonitor(cfg, JACOBIAN)
    taus = (1e-4, -2e-4, 3e-4)
    nis = [(0.5, 0.5, 0.5)] * 40
    nis[20] = (0.5, 40.0, 0.5)  # one hop far out: a reflection's peak taken once
    verdicts = run(monitor, [hop(k, taus, v) for k, v in enumerate(nis)])
    assert all(v.ok for v in verdicts)
    bad = [(0.5, 12.0 if k % 2 else 0.5, 0.5) for k in range(2 * cfg.window_hops)]
    verdicts = run(monitor, [hop(40 + k, taus, v) for k, v in enumerate(bad)])
    tripped = [v for v in verdicts if not v.ok]
    assert tripped and all(v.failed == (1,) for v in tripped)
    assert INNOVATION in tripped[0].tests[0]
    assert tripped[0].detail() == "integrity: S2 (innovation)"


def test_a_failed_source_resumes_only_after_passing_for_resume_s() -> None:
    cfg = IntegrityConfig(resume_s=0.5)
    monitor = IntegrityMonitor(cfg, JACOBIAN)
    taus = (1e-4, -2e-4, 3e-4)
    hops = [hop(k, taus, (30.0, 0.5, 0.5)) for k in range(cfg.nis_count)]
    hops += [hop(cfg.nis_count + k, taus) for k in range(60)]
    verdicts = run(monitor, hops)
    failed = [k for k, v in enumerate(verdicts) if not v.ok]
    assert failed[0] == cfg.nis_count - 1
    # the window still holds nis_count outliers for window_hops - nis_count + 1 hops, then
    # the source passes, and resumes resume_s after its last failure
    last_failure = cfg.window_hops - 1
    assert failed[-1] == last_failure + round(cfg.resume_s / HOP_S) - 1
    assert verdicts[failed[-1]].tests == ((),)  # resuming: no test fails any more
    assert "resuming" in verdicts[failed[-1]].detail()


def test_the_innovation_false_alarm_rate_is_the_binomial_tail_for_independent_hops() -> None:
    """chi-square(1) NIS values, independent: the share of hops at which the test fails is
    P(>= m of W exceed the gate); a lax configuration makes it large enough to count."""
    cfg = IntegrityConfig(nis_gate=2.0, nis_count=3, window_hops=6, resume_s=0.0)
    monitor = IntegrityMonitor(cfg, np.zeros((1, 3)))
    rng = np.random.default_rng(3)
    n = 40000
    values = rng.chisquare(1, n)
    fails = 0
    for k, v in enumerate(values):
        sources = (SourceTdoa(0.0, 3e-6, 0.9, TRACKING, float(v)),)
        verdict = monitor.check(TdoaTracks(k, k * HOP_S, sources), None, None)
        fails += INNOVATION in (verdict.tests[0] if verdict.tests else ())
    expected = cfg.innovation_false_alarm()
    assert 0.05 < expected < 0.2
    # binomial standard error of a share of 40000 correlated-by-overlap hops, x 4
    assert abs(fails / n - expected) < 4 * np.sqrt(expected * (1 - expected) / n) * 3
    assert IntegrityConfig().innovation_false_alarm() < 1e-7  # the default: 5 of 10 at 1 %


def test_a_still_array_whose_track_jumps_fails_the_motion_test_on_that_track() -> None:
    cfg = IntegrityConfig()
    monitor = IntegrityMonitor(cfg, JACOBIAN)
    taus = np.array([1e-4, -2e-4, 3e-4])
    rng = np.random.default_rng(5)
    hops = [hop(k, taus + rng.normal(0, 3e-6, 3)) for k in range(40)]
    assert all(v.ok for v in run(monitor, hops, np.zeros(3), np.zeros(3)))
    jumped = taus + np.array([0.0, 0.0, 70e-6])  # track 3 now on a reflection 1.1 samples off
    verdicts = run(monitor, [hop(40 + k, jumped + rng.normal(0, 3e-6, 3)) for k in range(10)],
                   np.zeros(3), np.zeros(3))
    assert not verdicts[0].ok and verdicts[0].failed == (2,)
    assert verdicts[0].tests == ((MOTION,),)


def test_tau_changes_that_one_motion_explains_pass_and_others_fail() -> None:
    """The array moves at u; the tracker was given tau_rate = J u: changes along it pass.
    Changes of the same size that the commanded motion does not explain fail."""
    cfg = IntegrityConfig()
    u = np.array([0.05, -0.03, 0.1])
    rate = JACOBIAN @ u
    taus = np.array([1e-4, -2e-4, 3e-4])
    monitor = IntegrityMonitor(cfg, JACOBIAN)
    hops = [hop(k, taus + rate * k * HOP_S) for k in range(60)]
    assert all(v.ok for v in run(monitor, hops, rate, u))
    monitor = IntegrityMonitor(cfg, JACOBIAN)
    reversed_ = [hop(k, taus - rate * k * HOP_S) for k in range(60)]  # the other way
    assert not all(v.ok for v in run(monitor, reversed_, rate, u))


def test_a_track_whose_peaks_do_not_sound_like_its_source_fails_the_signature_test() -> None:
    cfg = IntegrityConfig()
    monitor = IntegrityMonitor(cfg, JACOBIAN)
    taus = (1e-4, -2e-4, 3e-4)
    own = [hop(k, taus, mismatch=(0.1, 0.15, 0.05)) for k in range(30)]
    assert all(v.ok for v in run(monitor, own))
    other = [hop(30 + k, taus, mismatch=(0.1, 0.7, 0.05)) for k in range(cfg.window_hops)]
    verdicts = run(monitor, other)
    assert not verdicts[-1].ok and verdicts[-1].failed == (1,)
    assert SIGNATURE in verdicts[-1].tests[0]


def test_tracks_not_tracking_are_not_tested() -> None:
    monitor = IntegrityMonitor(IntegrityConfig(), JACOBIAN)
    states = (TRACKING, TrackState.COASTING, TrackState.LOST)
    hops = [hop(k, (1e-4, -2e-4 + k * 1e-5, 3e-4), (0.5, -1.0, -1.0), states=states)
            for k in range(40)]
    assert all(v.ok for v in run(monitor, hops, np.zeros(3), np.zeros(3)))


def test_a_track_re_acquired_away_from_its_source_fails_until_it_is_back() -> None:
    """The array held still: track 3 is lost for a while, comes back 300 us away (a
    reflection, another source) and fails; back on its source's tau it passes again."""
    cfg = IntegrityConfig(resume_s=0.0)
    monitor = IntegrityMonitor(cfg, JACOBIAN)
    taus = np.array([1e-4, -2e-4, 3e-4])
    lost = (TRACKING, TRACKING, TrackState.LOST)
    still = np.zeros(3)
    hops = [hop(k, taus) for k in range(20)]
    hops += [hop(20 + k, taus, (0.5, 0.5, -1.0), states=lost) for k in range(30)]
    assert all(v.ok for v in run(monitor, hops, still, still))
    elsewhere = taus + np.array([0.0, 0.0, -3e-4])
    verdicts = run(monitor, [hop(50 + k, elsewhere) for k in range(40)], still, still)
    assert all(v.failed == (2,) and REACQUIRED in v.tests[0] for v in verdicts)
    back = run(monitor, [hop(90 + k, taus) for k in range(30)], still, still)
    assert not any(REACQUIRED in t for v in back for t in v.tests)
    # the jump back stays in the motion window for its span, then every test passes
    settled = back[round(cfg.motion_window_s / HOP_S) + 1:]
    assert settled and all(v.ok for v in settled)


def test_a_track_re_acquired_where_the_motion_took_its_source_passes() -> None:
    cfg = IntegrityConfig()
    u = np.array([0.05, 0.0, 0.1])
    rate = JACOBIAN @ u
    monitor = IntegrityMonitor(cfg, JACOBIAN)
    taus = np.array([1e-4, -2e-4, 3e-4])
    lost = (TRACKING, TRACKING, TrackState.COASTING)
    states = [(TRACKING,) * 3] * 20 + [lost] * 20 + [(TRACKING,) * 3] * 20
    hops = [hop(k, taus + rate * k * HOP_S, states=s) for k, s in enumerate(states)]
    assert all(v.ok for v in run(monitor, hops, rate, u))


@pytest.mark.parametrize(("sliding_confidence", "fails_on_return"), [(0.5, False), (0.95, True)])
def test_only_a_sure_hop_renews_the_anchor_of_the_reacquired_test(
        sliding_confidence: float, fails_on_return: bool) -> None:
    """The array held still: track 3 slides 1 us a hop (too slowly for the motion test) 250 us
    away, is lost, and comes back on its source's tau. Slid at a middling confidence, its
    anchor stayed where the tracker was sure (its source): the return passes. Slid at a
    confidence above ``anchor_confidence``, the slide was its anchor, and the return fails."""
    monitor = IntegrityMonitor(IntegrityConfig(resume_s=0.0), JACOBIAN)
    taus = np.array([1e-4, -2e-4, 3e-4])
    still = np.zeros(3)
    sure, sliding = (0.9, 0.9, 0.95), (0.9, 0.9, sliding_confidence)
    hops = [hop(k, taus, confidence=sure) for k in range(20)]
    hops += [hop(20 + k, taus - np.array([0.0, 0.0, 1e-6 * k]), confidence=sliding)
             for k in range(250)]
    lost = (TRACKING, TRACKING, TrackState.LOST)
    hops += [hop(270 + k, taus, (0.5, 0.5, -1.0), states=lost) for k in range(30)]
    assert all(v.ok for v in run(monitor, hops, still, still))
    back = run(monitor, [hop(300 + k, taus) for k in range(5)], still, still)
    assert any(REACQUIRED in t for v in back for t in v.tests) is fails_on_return

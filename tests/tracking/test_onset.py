"""Identification after a silence: the onset's TDOA picks the direct path among reflections."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from service.config import IdentificationConfig
from service.dsp.gcc_phat import FrameCheck, GccResult
from service.errors import ConfigError
from service.experiments.setup import Reverb, Setup
from service.geometry import FieldModel, MicPair, ideal_tau
from service.messages import Pose2D
from service.scene import PoseConfig
from service.sources import make_source
from service.sources.schedule import SourceSchedule
from service.tracking import TdoaTracker
from service.tracking.identification import IdentificationAccumulator
from service.tracking.onset import OnsetTdoa, onset_gcc_peak
from service.tracking.phases import IdentificationPhases

FS = 48000
A = 0.2 / 343.0
DIRECT = 10  # samples: mic 2 hears the direct path 10 samples after mic 1 (tau = +208 us)
ECHO = -6  # the reflection: mic 1 hears it 6 samples after mic 2 (tau = -125 us)


def echo_scene(rng: np.random.Generator, silence: int = 9600, n: int = 24000) -> np.ndarray:
    """(silence + n, 2): noise at -40 dB, then a white source whose direct path reaches mic 1
    at `silence`, and a 1.5x stronger reflection 3 ms later (it wins in steady state)."""
    s = rng.standard_normal(n + 400)
    out = 0.01 * rng.standard_normal((silence + n, 2))
    late = round(3e-3 * FS)
    for gain, lag1, lag2, delay in ((1.0, 0, DIRECT, 0), (1.5, -ECHO, 0, late)):
        for ch, lag in ((0, lag1), (1, lag2)):
            start = silence + delay + lag
            out[start:, ch] += gain * s[: len(out) - start]
    return out


def test_the_onset_gives_the_direct_path_the_steady_state_the_reflection() -> None:
    x = echo_scene(np.random.default_rng(0))
    onset = OnsetTdoa(FS, 1.05 * A, quiet_s=0.1)
    onset.feed(x, first_sample=1000)
    estimate = onset.estimate()
    assert estimate is not None
    assert estimate.tau_s == pytest.approx(DIRECT / FS, abs=2e-6)
    assert abs(estimate.onset_sample - (1000 + 9600)) <= round(1e-3 * FS)
    steady, _ = onset_gcc_peak(x[-8192:], FS, 1.05 * A)  # what a long window sees
    assert steady == pytest.approx(ECHO / FS, abs=2e-6)


def test_ragged_blocks_give_the_one_block_estimate() -> None:
    x = echo_scene(np.random.default_rng(1))
    whole = OnsetTdoa(FS, 1.05 * A, quiet_s=0.1)
    whole.feed(x, 0)
    streamed = OnsetTdoa(FS, 1.05 * A, quiet_s=0.1)
    rng, start = np.random.default_rng(2), 0
    while start < len(x):
        n = int(rng.integers(1, 3000))
        streamed.feed(x[start:start + n], start)
        start += n
    assert streamed.estimate() == whole.estimate()


def test_a_fade_in_a_click_in_the_gap_and_a_nan_before_the_onset() -> None:
    """The source fades in over 5 ms (the simulated rooms' ramp); a loud click 50 ms before
    the expected onset and a NaN 8 ms before it must not be taken for it."""
    x = echo_scene(np.random.default_rng(4))
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.clip((np.arange(len(x)) - 9600) / 240, 0, 1))
    x = x * np.maximum(ramp, 0.01)[:, None]  # the noise floor stays, the source fades in
    x[9600 - 2400, :] += 5.0  # a click reaching both microphones at once (tau 0)
    x[9600 - 384, 0] = np.nan
    gap_s = 9600 / FS
    onset = OnsetTdoa(FS, 1.05 * A, quiet_s=gap_s - 0.02, latest_s=gap_s + 0.15)
    onset.feed(x, 0)
    estimate = onset.estimate()
    assert estimate is not None
    assert estimate.tau_s == pytest.approx(DIRECT / FS, abs=2e-6)
    early = OnsetTdoa(FS, 1.05 * A, quiet_s=0.02)  # armed before the click: takes it
    early.feed(x, 0)
    assert early.estimate() is None or abs(early.estimate().tau_s - DIRECT / FS) > 20e-6


@pytest.mark.parametrize("case", ["steady noise", "too short", "nan", "dead mic 2"])
def test_no_onset_no_estimate(case: str) -> None:
    rng = np.random.default_rng(3)
    onset = OnsetTdoa(FS, 1.05 * A, quiet_s=0.1)
    if case == "steady noise":  # a source playing from the start: no rise after the silence
        onset.feed(rng.standard_normal((24000, 2)), 0)
    elif case == "too short":  # the onset is there, its window not yet
        onset.feed(echo_scene(rng)[: 9600 + 40], 0)
    elif case == "nan":
        x = echo_scene(rng)
        x[9700, 1] = np.nan
        onset.feed(x, 0)
    else:
        x = echo_scene(rng)
        x[:, 1] = 0.0
        onset.feed(x, 0)
    assert onset.estimate() is None


def _gcc(taus_us: list[float]) -> GccResult:
    taus = np.array(taus_us) * 1e-6
    heights = np.linspace(1.0, 0.5, len(taus))
    return GccResult(taus, heights, np.ones((len(taus), 2)), np.ones(2), 0.0, FrameCheck.OK)


def test_identification_takes_the_peak_nearest_the_onset_or_the_onset_itself() -> None:
    acc = IdentificationAccumulator(settle_hops=0)
    for k in range(6):  # the reflection at -125 us is always the highest peak
        acc.add(_gcc([-125.0, 208.0 + k % 3, 40.0]))
    assert acc.finish(0).tau_s == pytest.approx(-125e-6)
    assert acc.finish(0, onset_tau_s=205e-6, match_s=25e-6).tau_s == pytest.approx(209e-6)
    lone = acc.finish(0, onset_tau_s=330e-6, match_s=25e-6)  # no hop has a peak there
    assert lone.tau_s == pytest.approx(330e-6)


def test_a_gap_must_fit_in_the_slot_and_the_schedule_leaves_it_silent() -> None:
    tracker = TdoaTracker(Setup().tdoa(), 2, 0.2, FS)
    with pytest.raises(ConfigError, match="gap"):
        IdentificationPhases(tracker, 0.5, gap_s=0.25)
    with pytest.raises(ValidationError, match="gap_s"):
        IdentificationConfig(seconds_per_source=1.0, gap_s=0.5)
    gains = SourceSchedule(2, 1.0, fade_s=0.0, lead_in_s=0.25).gains(0, 2 * FS, FS)
    t = np.arange(2 * FS) / FS
    assert np.all(gains[0][t < 0.25] == 0) and np.all(gains[0][(t >= 0.25) & (t < 1)] == 1)
    assert np.all(gains[1][t < 1.25] == 0) and np.all(gains[1][t >= 1.25] == 1)


@pytest.mark.timeout(120)
def test_a_gap_identifies_the_direct_paths_at_rt60_300_ms() -> None:
    """Known geometry: a rooms-campaign start (RT60 300 ms) where identification without a
    gap puts S1 142 us and S2 239 us off (a reflection each); with a 0.3 s gap every source
    is within one sample (20.8 us) of its true TDOA."""
    start = Pose2D(0.735, 0.454, math.radians(-29.1))
    setup = Setup(reverb=Reverb(rt60_s=0.3))
    positions = np.array([s.position for s in setup.sources()])
    truth = ideal_tau(start, positions, MicPair(0.2), FieldModel.NEAR)
    errors = {}
    for slot, gap in ((0.6, 0.0), (0.9, 0.3)):
        room = setup.room_config(seed=4).model_copy(update={
            "identification_s": slot, "identification_gap_s": gap,
            "start_pose": PoseConfig(x=start.x, y=start.y, theta_deg=math.degrees(start.theta))})
        tracker = TdoaTracker(setup.tdoa(), 3, room.mic_spacing, room.sample_rate)
        phases = IdentificationPhases(tracker, slot, gap)
        with make_source(room) as source:
            while (block := source.read()) is not None and not phases.done:
                if phases.advance(block) is not None:
                    tracker.push(block)
        assert tracker.identity is not None
        errors[gap] = np.abs(tracker.identity.taus() - truth)
    assert np.sum(errors[0.0] > 20.8e-6) >= 1
    assert np.all(errors[0.3] <= 20.8e-6)


def test_a_lead_in_longer_than_the_slot_is_refused() -> None:
    with pytest.raises(ValueError, match="lead-in"):
        SourceSchedule(2, 1.0, lead_in_s=1.0)

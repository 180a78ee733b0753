"""RT60 measurement on known decays; start-pose sampling constraints and determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.experiments.rt60 import decay_time, energy_decay_db, room_decay_times
from service.experiments.setup import FIG4_HOME, FOURTH_SOURCE, Reverb, Setup
from service.experiments.starts import StartArea, forward_line_starts, uniform_starts
from service.geometry import directions_and_distances
from service.kinematics import Mounting
from service.scene import DEFAULT_SCENE

FS = 16000


@pytest.mark.parametrize("rt60", [0.1, 0.3, 0.6])
def test_decay_time_of_an_exponential_noise_tail(rt60: float) -> None:
    """Mean over 8 noise realisations (one realisation scatters by ~10 % at 0.1 s)."""
    rng = np.random.default_rng(1)
    t = np.arange(int(2.5 * rt60 * FS)) / FS
    t20, t30 = [], []
    for _ in range(8):
        h = rng.standard_normal(t.size) * 10 ** (-3 * t / rt60)  # -60 dB of energy at rt60
        h[0] = 5.0  # a direct path in front of the tail
        t20.append(decay_time(h, FS, -5, -25))
        t30.append(decay_time(h, FS, -5, -35))
    assert np.mean(t20) == pytest.approx(rt60, rel=0.06)
    assert np.mean(t30) == pytest.approx(rt60, rel=0.06)


def test_edc_starts_at_zero_db_and_decreases() -> None:
    edc = energy_decay_db(np.array([1.0, 0.5, 0.25, 0.0]))
    assert edc[0] == 0.0 and np.all(np.diff(edc) <= 0)


def test_decay_time_is_nan_when_the_decay_is_too_short() -> None:
    h = np.zeros(100)
    h[0] = 1.0
    h[1] = 0.5  # only ~-7 dB of decay to fit
    assert math.isnan(decay_time(h, FS, -5, -25))


def test_simulated_room_reverberation_grows_as_gamma_falls() -> None:
    t30 = [room_decay_times(Setup(reverb=Reverb(gamma=g)).room_config(), FIG4_HOME).t30_s
           for g in (0.9, 0.7)]
    assert 0.03 < t30[0] < t30[1] < 0.2


def test_uniform_starts_keep_sources_in_front_and_margins() -> None:
    sources = np.array([*DEFAULT_SCENE.sources, FOURTH_SOURCE])
    area = StartArea()
    starts = uniform_starts(40, sources, FIG4_HOME, seed=3, area=area)
    assert len(starts) == 40
    for pose in starts:
        alpha, ell = directions_and_distances(pose, sources)
        margin = math.radians(area.axis_margin_deg) - 1e-3
        assert np.all((alpha >= margin) & (alpha <= math.pi - margin)), pose
        assert np.all(ell >= area.source_margin_m)
        assert -30.0 <= math.degrees(pose.theta) <= 30.0
        assert area.wall_margin_m <= pose.x <= area.room_xy[0] - area.wall_margin_m
        assert area.wall_margin_m <= pose.y <= area.room_xy[1] - area.wall_margin_m
    again = uniform_starts(40, sources, FIG4_HOME, seed=3, area=area)
    other = uniform_starts(40, sources, FIG4_HOME, seed=4, area=area)
    assert again == starts and other != starts


def test_forward_line_starts_have_the_home_straight_ahead() -> None:
    mounting = Mounting()
    home_base = mounting.base_pose(FIG4_HOME)
    for start in forward_line_starts(FIG4_HOME, np.array([-0.4, 0.7]), mounting):
        base = mounting.base_pose(start)
        assert base.theta == pytest.approx(home_base.theta)
        to_home = math.atan2(home_base.y - base.y, home_base.x - base.x)
        lateral = math.sin(to_home - base.theta) * math.hypot(home_base.x - base.x,
                                                              home_base.y - base.y)
        assert abs(lateral) < 1e-9

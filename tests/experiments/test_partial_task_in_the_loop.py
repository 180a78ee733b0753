"""The supervisor's partial task in the acoustic closed loop: Fig. 4's start beside S1 at
gamma 0.9 (run 61), where S1's reflections hide S3 from the still robot."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from service.control.config import ControlConfig
from service.control.interaction import InteractionStrategy
from service.experiments.campaign import make_specs, run_spec, teach
from service.experiments.setup import FIG4_HOME, Reverb, Setup
from service.experiments.starts import uniform_starts
from service.pipeline.supervisor import SupervisorConfig

RUN = 61  # (4.13, 2.13, 13 deg), 0.6 m from S1


@pytest.fixture(scope="module")
def beside_s1():
    setup = Setup(
        reverb=Reverb(gamma=0.9),
        control=ControlConfig(strategy=InteractionStrategy.DESIRED_DISTANCE),
    )
    sources = np.array([s.position for s in setup.sources()])
    starts = uniform_starts(99, sources, FIG4_HOME, 0)
    condition = setup.condition("gamma 0.9", FIG4_HOME, 0)
    return condition, teach(condition), starts


def run_with(beside_s1, supervisor: SupervisorConfig):
    """Run 61 of the campaign: its start and its seed (the room's signals and noise)."""
    condition, taught, starts = beside_s1
    condition = replace(condition, settings=replace(condition.settings, supervisor=supervisor))
    return run_spec(make_specs(condition, taught, starts, 0)[RUN])


@pytest.mark.timeout(120)
def test_held_still_the_robot_never_hears_s3_again(beside_s1) -> None:
    record = run_with(beside_s1, SupervisorConfig(partial_task_s=0.0))
    assert not record.success
    assert record.hold_fraction > 0.95
    moved = record.path[-1, :2] - record.path[0, :2]
    assert np.hypot(*moved) < 0.01


@pytest.mark.timeout(120)
def test_the_partial_task_moves_it_until_s3_is_back_and_it_homes(beside_s1) -> None:
    record = run_with(beside_s1, SupervisorConfig())
    assert record.success, record
    assert record.position_error_m < 0.02 and record.heading_error_deg < 1.0
    assert record.converged_at_s is not None
    assert record.hold_fraction < 0.2  # the 1 s hold before the partial task, a few hops more

"""The compiled servo step against the law's Python API: bit for bit the same command,
diagnostics, motion prior and twist; None wherever the Python path raises."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from service.control.config import AdaptiveGainConfig, ControlConfig
from service.control.interaction import InteractionStrategy, predicted_tau_rate
from service.control.law import DofSelection, ServoLaw
from service.control.step import ServoStep
from service.errors import AuralServoError
from service.geometry import MicPair, directions_and_distances, ideal_tau
from service.kinematics import DriveModel, Mounting
from service.pipeline.servo import untrusted_clamped
from service.scene import DEFAULT_SCENE

MICS = MicPair(0.2)
SOURCES = DEFAULT_SCENE.source_array()
HOME = DEFAULT_SCENE.home.to_pose()
MOUNTING = Mounting(offset_x=0.12, offset_y=-0.03, yaw=-1.4)


def make_law(
    strategy: InteractionStrategy, model: DriveModel, adaptive: bool, n: int = 3
) -> ServoLaw:
    sources = SOURCES[:n]
    _, ell_star = directions_and_distances(HOME, sources)
    config = ControlConfig(
        strategy=strategy, adaptive_gain=AdaptiveGainConfig() if adaptive else None
    )
    dof = DofSelection.for_base(model, MOUNTING)
    return ServoLaw.for_home(config, ideal_tau(HOME, sources, MICS), MICS.max_tau, ell_star, dof)


def python_path(law, model, taus, weights, distance):
    """What ServoStage computed before the compiled step, or None where it raises."""
    trusted = [w > 0 for w in weights]
    try:
        features = law.features(untrusted_clamped(taus.copy(), trusted, law.max_tau))
        command = law.compute_features(features, distance, weights, stamp=2.0)
        twist = MOUNTING.mic_to_base(command.u, stamp=2.0)
        rate = predicted_tau_rate(features, distance, command.u)
    except AuralServoError:
        return None
    linear_y = 0.0 if model is DriveModel.UNICYCLE else twist.linear_y
    if not all(map(math.isfinite, (twist.linear_x, linear_y, twist.angular_z))):
        return None
    return command, (twist.linear_x, linear_y, twist.angular_z), rate


def random_hops(rng: np.random.Generator, n: int = 60, sources: int = 3):
    """Random hops near and far from the home: taus up to beyond end-fire, some untrusted
    (weight 0), distances around ell*."""
    tau_star = ideal_tau(HOME, SOURCES[:sources], MICS)
    for k in range(n):
        spread = (1e-5, 1e-4, 4e-4)[k % 3]
        taus = tau_star + rng.normal(0.0, spread, sources)
        weights = [float(w) if w > 0.3 else 0.0 for w in rng.uniform(0.0, 1.0, sources)]
        distance = rng.uniform(0.5, 4.0, sources)
        yield taus, weights, distance


@pytest.mark.parametrize(
    ("strategy", "model", "adaptive"),
    list(itertools.product(InteractionStrategy, DriveModel, (False, True))),
)
def test_the_compiled_step_is_the_python_path_bit_for_bit(strategy, model, adaptive) -> None:
    assert compare_paths(make_law(strategy, model, adaptive), model, 3) > 20


@pytest.mark.parametrize("n", [1, 2])
@pytest.mark.parametrize("strategy", list(InteractionStrategy))
def test_with_one_or_two_sources_too(strategy: InteractionStrategy, n: int) -> None:
    """One source: numpy's J_tau @ u is a dot product there, not a gemv (they differ by an
    ulp), and the motion prior must round as the Python path's."""
    law = make_law(strategy, DriveModel.HOLONOMIC, False, n)
    assert compare_paths(law, DriveModel.HOLONOMIC, n, hops=600) > 100


def compare_paths(law: ServoLaw, model: DriveModel, n: int, hops: int = 60) -> int:
    """Hops where both paths computed a command (asserted equal to the bit)."""
    step = ServoStep(law, MOUNTING, model)
    compared = 0
    for taus, weights, distance in random_hops(np.random.default_rng(7), hops, n):
        expected = python_path(law, model, taus, weights, distance)
        got = step.run(taus.tolist(), weights, distance, 2.0)
        if expected is None:
            assert got is None
            continue
        command, twist, rate = expected
        assert got is not None
        assert got.command.u.tobytes() == command.u.tobytes()
        assert got.command.error.tobytes() == command.error.tobytes()
        assert got.command.diagnostics == command.diagnostics
        assert got.command.stamp == command.stamp
        assert (got.linear_x, got.linear_y, got.angular_z) == twist
        assert got.tau_rate.tobytes() == rate.tobytes()
        compared += 1
    return compared


@pytest.mark.parametrize(
    ("taus", "weights", "distance"),
    [
        ((np.nan, 0.0, 1e-4), (0.9, 0.9, 0.9), (1.0, 1.0, 1.0)),  # NaN tau
        ((1e-3, 0.0, 1e-4), (0.9, 0.9, 0.9), (1.0, 1.0, 1.0)),  # beyond end-fire
        ((1e-4, 0.0, 1e-4), (0.9, 1.5, 0.9), (1.0, 1.0, 1.0)),  # weight beyond 1
        ((1e-4, 0.0, 1e-4), (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)),  # nothing weighted
        ((1e-4, 0.0, 1e-4), (0.9, 0.9, 0.9), (1.0, 0.0, 1.0)),  # zero distance
        ((1e-4, 0.0, 1e-4), (0.9, 0.9, 0.9), (1.0, np.inf, 1.0)),
        ((1e-4, 0.0, 1e-4), (0.9, 0.9, 0.9), (1.0, 1.0)),  # two distances for three
    ],
)
def test_inputs_the_python_path_refuses_are_left_to_it(taus, weights, distance) -> None:
    law = make_law(InteractionStrategy.CURRENT, DriveModel.HOLONOMIC, False)
    step = ServoStep(law, MOUNTING, DriveModel.HOLONOMIC)
    assert step.run(list(taus), list(weights), np.array(distance), 1.0) is None


def test_an_untrusted_track_beyond_end_fire_is_clamped_as_the_stage_does() -> None:
    law = make_law(InteractionStrategy.DESIRED_DISTANCE, DriveModel.HOLONOMIC, False)
    step = ServoStep(law, MOUNTING, DriveModel.HOLONOMIC)
    taus = ideal_tau(HOME, SOURCES, MICS) + 1e-5
    taus[1] = math.inf  # a coasting track far beyond A: weight 0, clamped to A
    weights = [0.9, 0.0, 0.9]
    ell_star = law.interaction.desired_distance
    expected = python_path(law, DriveModel.HOLONOMIC, taus, weights, ell_star)
    got = step.run(taus.tolist(), weights, ell_star, 2.0)
    assert expected is not None and got is not None
    assert got.command.u.tobytes() == expected[0].u.tobytes()
    assert got.tau_rate.tobytes() == expected[2].tobytes()

"""The compiled hop of the law (``ServoLaw.step``) against the numpy reference of
``tests/reference/control.py`` on seeded random feature sets, for every strategy, drive, gain
and mounting: commands within 1e-9 relative, identities (rank, damping, saturation, the
reason for a refusal) equal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from service.control.config import AdaptiveGainConfig, ControlConfig
from service.control.features import TdoaFeatures
from service.control.interaction import InteractionModel, InteractionStrategy
from service.control.law import DofSelection, ServoLaw
from service.errors import AuralServoError, ControlError, GeometryError
from service.kinematics import DriveModel, Mounting
from tests.reference.control import REFUSALS, ReferenceStep, reference_step

A = 0.2 / 343.0  # d / c [s]
RELATIVE = 1e-9
# what the law raises for each refusal of the reference
RAISED = dict(zip(REFUSALS, [
    (GeometryError, "NaN or Inf"), (GeometryError, "exceeds A"),
    (ControlError, "weights must be"), (ControlError, "weight 0"),
    (GeometryError, "distances ell must be"), (ControlError, "interaction matrix is zero"),
], strict=True))


def random_law(rng: np.random.Generator, strategy: InteractionStrategy) -> ServoLaw:
    """A law for 1-5 sources at a random home (now and then a degenerate one), drive,
    mounting, gain, limits and damping."""
    n = int(rng.integers(1, 6))
    config = ControlConfig(
        strategy=strategy,
        gain=float(rng.uniform(0.2, 2.0)),
        adaptive_gain=AdaptiveGainConfig() if rng.random() < 0.5 else None,
        max_linear_speed=float(rng.choice([0.02, 0.25, 10.0])),
        max_angular_speed=float(rng.choice([0.05, 0.6, 10.0])),
        damping_threshold=float(rng.choice([0.0, 0.02, 0.3])),
    )
    tau_star, ell_star = rng.uniform(-A, A, n), rng.uniform(0.5, 4.0, n)
    if rng.random() < 0.4:  # a degenerate home: S1 at end-fire, or S2 where S1 is
        if n == 1 or rng.random() < 0.5:
            tau_star[0] = rng.choice([-A, A])
        else:
            tau_star[1], ell_star[1] = tau_star[0], ell_star[0]
    desired = TdoaFeatures.measured(tau_star, A, config.tau_tolerance)
    model = InteractionModel(strategy, desired, ell_star)
    mounting = Mounting(*rng.uniform(-0.2, 0.2, 2), float(rng.uniform(-math.pi, math.pi)))
    drive = DriveModel.UNICYCLE if rng.random() < 0.4 else DriveModel.HOLONOMIC
    return ServoLaw(config, model, DofSelection.for_base(drive, mounting))


def random_hop(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tau (n,) [s], ell (n,) [m], weights (n,)): anywhere, some at or beyond end-fire, some
    of weight 0, now and then two on one spot or a value that the law must refuse."""
    tau = rng.uniform(-1.1 * A, 1.1 * A, n)
    ell = rng.uniform(0.3, 5.0, n)
    weights = np.where(rng.random(n) < 0.25, 0.0, rng.uniform(0.05, 1.0, n))
    bad = rng.integers(0, 10)
    i = int(rng.integers(0, n))
    if bad == 0:
        tau[i] = rng.choice([math.nan, math.inf, -math.inf])
    elif bad == 1:
        weights[i] = rng.choice([math.nan, -0.1, 1.5])
    elif bad == 2:
        ell[i] = rng.choice([0.0, -1.0, math.inf, math.nan])
    elif bad == 3:
        weights[:] = 0.0
    elif bad == 4:
        tau[0] = rng.choice([-A, A])  # S1 at end-fire exactly: a zero row
    elif bad == 5 and n > 1:
        tau[1], ell[1] = tau[0], ell[0]  # S2 where S1 is: two equal rows
    return tau, ell, weights


def assert_close(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    """Within RELATIVE of the expected vector's largest entry."""
    scale = float(np.max(np.abs(expected), initial=0.0))
    np.testing.assert_allclose(actual, expected, rtol=0, atol=RELATIVE * scale + 1e-300,
                               err_msg=what)


def assert_same_hop(law: ServoLaw, tau: np.ndarray, ell: np.ndarray, weights: np.ndarray,
                    expected: ReferenceStep) -> None:
    step = law.step(tau, ell, weights)
    command, d = step.command, step.command.diagnostics
    assert (d.rank, d.damped, d.saturated) == (expected.rank, expected.damped, expected.saturated)
    assert_close(command.u, expected.u, "u")
    assert_close(command.error, expected.error, "e")
    assert_close(step.tau_rate, expected.tau_rate, "tau_rate")
    assert_close(step.twist.as_array(), expected.twist, "twist")
    assert_close(np.array(d.singular_values), expected.singular_values, "singular values")
    assert d.gain == pytest.approx(expected.gain, rel=RELATIVE)
    assert d.error_norm == pytest.approx(expected.error_norm, rel=RELATIVE)
    # the smallest singular value is known to eps x the largest: its ratio to eps x cond
    assert d.condition_number == pytest.approx(
        expected.condition_number, rel=max(RELATIVE, 1e-14 * expected.condition_number))


@pytest.mark.parametrize("strategy", list(InteractionStrategy))
def test_the_compiled_hop_equals_the_reference_on_random_feature_sets(
    strategy: InteractionStrategy,
) -> None:
    rng = np.random.default_rng(list(InteractionStrategy).index(strategy))
    seen = {"command": 0, "saturated": 0, "damped": 0, "rank deficient": 0, "unicycle": 0}
    refused = dict.fromkeys(REFUSALS, 0)
    for _ in range(80):
        law = random_law(rng, strategy)
        for _ in range(10):
            tau, ell, weights = random_hop(rng, law.n)
            expected = reference_step(law, tau, ell, weights)
            if isinstance(expected, str):
                error, message = RAISED[expected]
                with pytest.raises(AuralServoError, match=message) as raised:
                    law.step(tau, ell, weights)
                assert type(raised.value) is error
                refused[expected] += 1
                continue
            assert_same_hop(law, tau, ell, weights, expected)
            seen["command"] += 1
            seen["saturated"] += expected.saturated
            seen["damped"] += expected.damped
            seen["rank deficient"] += expected.rank < expected.singular_values.size
            seen["unicycle"] += law.dof.model is DriveModel.UNICYCLE
    # every branch was taken: the comparison covers them all
    assert all(count >= 5 for count in seen.values()), seen
    assert all(count >= 1 for count in refused.values()), refused

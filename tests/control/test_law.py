"""The control law: exponential decay, convergence of every strategy, saturation, weights,
damping, adaptive gain and the errors it raises."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from service.control.compiled import adaptive_gain, saturate
from service.control.config import AdaptiveGainConfig, ControlConfig
from service.control.interaction import InteractionStrategy
from service.control.law import DofSelection, ServoLaw, pseudo_inverse
from service.errors import AuralServoError, ControlError
from service.geometry import MicPair, directions_and_distances, ideal_tau
from service.kinematics import DriveModel
from service.messages import Pose2D
from service.scene import DEFAULT_SCENE, PoseConfig
from service.simulation.ideal import IdealLoopSettings, run_ideal_homing

MICS = MicPair(0.2)
SOURCES = DEFAULT_SCENE.source_array()
HOME = DEFAULT_SCENE.home.to_pose()


def home_law(**overrides) -> ServoLaw:
    _, ell_star = directions_and_distances(HOME, SOURCES)
    config = ControlConfig(strategy=InteractionStrategy.CURRENT, **overrides)
    return ServoLaw.for_home(config, ideal_tau(HOME, SOURCES, MICS), MICS.max_tau, ell_star)


def test_error_decays_exponentially_at_rate_lambda() -> None:
    gain = 0.8
    control = ControlConfig(
        strategy=InteractionStrategy.CURRENT, gain=gain, max_linear_speed=10, max_angular_speed=10
    )
    run = run_ideal_homing(control, settings=IdealLoopSettings(dt=0.002, max_time=6.0))
    norms = np.linalg.norm(run.errors, axis=1)
    keep = norms > 1e-3 * norms[0]
    slope = np.polyfit(run.times[keep], np.log(norms[keep]), 1)[0]
    assert slope == pytest.approx(-gain, rel=0.02)


@pytest.mark.parametrize("strategy", list(InteractionStrategy))
def test_every_strategy_converges_from_the_paper_start(strategy: InteractionStrategy) -> None:
    run = run_ideal_homing(ControlConfig(strategy=strategy))
    assert run.converged
    assert run.final_position_error_m <= 1e-3
    assert run.final_heading_error_deg <= 0.1
    assert np.all(np.isfinite(run.commands))


def test_unicycle_reaches_a_home_straight_ahead() -> None:
    # the default mounting points y_M forward: start 0.8 m behind the home, same heading
    scene = DEFAULT_SCENE.model_copy(
        update={
            "start": PoseConfig(
                x=3.1 - 0.8 * math.cos(math.radians(100)),
                y=1.75 - 0.8 * math.sin(math.radians(100)),
                theta_deg=10.0,
            )
        }
    )
    control = ControlConfig(strategy=InteractionStrategy.DESIRED_DISTANCE)
    settings = IdealLoopSettings(
        base_model=DriveModel.UNICYCLE, position_tolerance=0.01, heading_tolerance_deg=0.5
    )
    run = run_ideal_homing(control, scene, settings)
    assert run.converged


def test_saturation_keeps_direction_and_limits_every_axis() -> None:
    q = np.array([0.9, -0.3, 2.0])
    limits = np.array([0.25, 0.25, 0.6])
    scaled = q.copy()
    assert saturate(scaled, limits)
    assert np.all(np.abs(scaled) <= limits + 1e-15)
    assert np.max(np.abs(scaled) / limits) == pytest.approx(1.0)  # scaled no more than needed
    np.testing.assert_allclose(np.cross(scaled, q), 0.0, atol=1e-15)
    assert scaled @ q > 0
    same = np.array([0.1, 0.0, 0.1])
    assert not saturate(same, limits) and np.array_equal(same, [0.1, 0.0, 0.1])


def test_law_output_respects_limits_far_from_home() -> None:
    law = home_law(max_linear_speed=0.05, max_angular_speed=0.1)
    start = DEFAULT_SCENE.start.to_pose()
    _, ell = directions_and_distances(start, SOURCES)
    command = law.compute(ideal_tau(start, SOURCES, MICS), ell)
    assert command.diagnostics.saturated
    assert np.all(np.abs(command.u[:2]) <= 0.05 + 1e-12) and abs(command.u[2]) <= 0.1 + 1e-12


def test_diagnostics_report_rank_singular_values_and_condition() -> None:
    law = home_law()
    _, ell = directions_and_distances(HOME, SOURCES)
    command = law.compute(ideal_tau(HOME, SOURCES, MICS), ell)
    d = command.diagnostics
    assert d.rank == 3 and len(d.singular_values) == 3
    assert d.condition_number == pytest.approx(d.singular_values[0] / d.singular_values[-1])
    np.testing.assert_allclose(command.u, 0.0, atol=1e-12)  # at home, nothing to do


def test_weighted_pseudo_inverse_discounts_an_unreliable_source() -> None:
    sources = np.vstack((SOURCES, [[0.6, 3.0]]))
    _, ell_star = directions_and_distances(HOME, sources)
    law = ServoLaw.for_home(
        ControlConfig(
            strategy=InteractionStrategy.CURRENT, max_linear_speed=10, max_angular_speed=10
        ),
        ideal_tau(HOME, sources, MICS),
        MICS.max_tau,
        ell_star,
    )
    pose = Pose2D(HOME.x - 0.05, HOME.y + 0.03, HOME.theta + 0.02)
    _, ell = directions_and_distances(pose, sources)
    tau = ideal_tau(pose, sources, MICS)
    clean = law.compute(tau, ell).u
    corrupted = tau.copy()
    corrupted[3] += 150e-6  # an echo taken for source 4
    unweighted = law.compute(corrupted, ell).u
    weighted = law.compute(corrupted, ell, weights=[1, 1, 1, 0.02]).u
    assert np.linalg.norm(weighted - clean) < 0.1 * np.linalg.norm(unweighted - clean)


def test_a_feature_of_weight_zero_is_left_out_of_the_task() -> None:
    """Its zero row is not in the pseudo-inverse (rank 2, the condition of the two others),
    its error neither moves the robot nor sets the gain: the command is the law's on the
    two other features alone."""
    law = home_law(adaptive_gain=AdaptiveGainConfig(), max_linear_speed=10, max_angular_speed=10)
    pose = Pose2D(HOME.x - 0.3, HOME.y + 0.2, HOME.theta + 0.1)
    _, ell = directions_and_distances(pose, SOURCES)
    tau = ideal_tau(pose, SOURCES, MICS)
    partial = law.compute(tau, ell, weights=[1.0, 0.0, 1.0])
    d = partial.diagnostics
    assert d.rank == 2 and len(d.singular_values) == 2
    assert d.condition_number == pytest.approx(d.singular_values[0] / d.singular_values[1])
    _, ell_star = directions_and_distances(HOME, SOURCES)
    keep = [0, 2]
    two = ServoLaw.for_home(
        law.config, ideal_tau(HOME, SOURCES, MICS)[keep], MICS.max_tau, ell_star[keep]
    ).compute(tau[keep], ell[keep])
    np.testing.assert_allclose(partial.u, two.u, rtol=1e-12, atol=1e-15)
    assert partial.diagnostics.gain == pytest.approx(two.diagnostics.gain)
    changed = tau.copy()
    changed[1] = -tau[1]
    np.testing.assert_array_equal(law.compute(changed, ell, weights=[1.0, 0.0, 1.0]).u, partial.u)


def test_damped_least_squares_near_a_singularity_stays_bounded() -> None:
    task = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 1e-4]])
    plain = pseudo_inverse(task)
    damped = pseudo_inverse(task, damping_threshold=0.02)
    assert not plain.damped and damped.damped
    assert plain.condition_number > 1e4 and plain.rank == 3
    assert np.linalg.norm(damped.matrix) < 60  # ~ 1 / (2 mu)
    assert np.linalg.norm(plain.matrix) > 1e4


@pytest.mark.parametrize("shape", [(1, 3), (2, 3), (3, 3), (5, 3), (4, 2), (1, 2)])
def test_pseudo_inverse_matches_numpy_pinv_with_its_diagnostics(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(sum(shape))
    task = rng.normal(size=shape)
    result = pseudo_inverse(task)
    np.testing.assert_allclose(result.matrix, np.linalg.pinv(task), atol=1e-12)
    s = np.linalg.svd(task, compute_uv=False)
    np.testing.assert_allclose(result.singular_values, s, rtol=1e-12)
    assert result.rank == min(shape)
    assert result.condition_number == pytest.approx(s[0] / s[-1], rel=1e-12)


def test_pseudo_inverse_of_a_rank_deficient_task_drops_the_null_direction() -> None:
    task = np.array([[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 1.0]])  # rows 1, 2 parallel
    result = pseudo_inverse(task)
    assert result.rank == 2
    np.testing.assert_allclose(result.matrix, np.linalg.pinv(task, rcond=1e-6), atol=1e-12)
    with pytest.raises(ControlError, match="zero"):
        pseudo_inverse(np.zeros((3, 3)))


def test_adaptive_gain_is_large_near_goal_and_small_far() -> None:
    assert adaptive_gain(0.0, 2.0, 0.4, 4.0) == pytest.approx(2.0)
    assert adaptive_gain(100.0, 2.0, 0.4, 4.0) == pytest.approx(0.4)
    h = 1e-7  # slope -l0' at 0
    assert (adaptive_gain(h, 2.0, 0.4, 4.0) - 2.0) / h == pytest.approx(-4.0, rel=1e-5)
    values = [adaptive_gain(x, 2.0, 0.4, 4.0) for x in np.linspace(0, 5, 20)]
    assert all(a > b for a, b in itertools.pairwise(values))
    run = run_ideal_homing(ControlConfig(adaptive_gain=AdaptiveGainConfig()))
    assert run.converged


def test_unicycle_dof_selection_uses_the_columns_the_base_has() -> None:
    dof = DofSelection.for_base(DriveModel.UNICYCLE)
    # default mounting: base forward = +y_M, so the columns are (vy, wz)
    np.testing.assert_allclose(dof.matrix, [[0, 0], [1, 0], [0, 1]], atol=1e-15)
    law = ServoLaw(home_law().config, home_law().interaction, dof)
    start = DEFAULT_SCENE.start.to_pose()
    _, ell = directions_and_distances(start, SOURCES)
    u = law.compute(ideal_tau(start, SOURCES, MICS), ell).u
    assert abs(u[0]) < 1e-12 and np.all(np.isfinite(u))


@pytest.mark.parametrize(
    ("tau", "ell", "weights"),
    [
        ([math.nan, 0, 0], [1, 1, 1], None),
        ([math.inf, 0, 0], [1, 1, 1], None),
        ([-math.inf, 0, 0], [1, 1, 1], None),
        ([1e-3, 0, 0], [1, 1, 1], None),  # |tau| > A = 583 us
        ([], [1, 1, 1], None),
        ([1e-4, 0], [1, 1], None),  # 2 features for a 3-source home
        ([1e-4, 0, 0], [1, 1], None),
        ([1e-4, 0, 0], [1, 1, 1], [1, 1]),
        ([1e-4, 0, 0], [1, 1, 1], [0, 0, 0]),
        ([1e-4, 0, 0], [1, 1, 1], [1, math.nan, 1]),
        ([1e-4, 0, 0], [1, -1, 1], None),
    ],
)
def test_bad_input_raises_project_error_never_nan(tau, ell, weights) -> None:
    with pytest.raises(AuralServoError):
        home_law().compute(tau, ell, weights)


def test_current_strategy_needs_distances() -> None:
    with pytest.raises(ControlError):
        home_law().compute(ideal_tau(HOME, SOURCES, MICS))

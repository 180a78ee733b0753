"""The compiled one-sided Jacobi SVD of small tasks against LAPACK's (numpy's)."""

from __future__ import annotations

import numpy as np
import pytest

from service.control.compiled import tau_rows
from service.control.law import pseudo_inverse
from service.control.small_svd import jacobi_svd, orthogonalise, svd_pseudo_inverse
from service.errors import ControlError

EPS = np.finfo(np.float64).eps


def _random_tasks(count: int, seed: int) -> list[np.ndarray]:
    """Tasks of 1-6 rows and 1-3 columns over six decades; a quarter of them with a row
    parallel to another up to rounding, a quarter with one nearly parallel (a weakly
    conditioned task)."""
    rng = np.random.default_rng(seed)
    tasks = []
    for i in range(count):
        k, m = int(rng.integers(1, 7)), int(rng.integers(1, 4))
        task = rng.normal(size=(k, m)) * 10.0 ** rng.uniform(-3, 3)
        if i % 4 == 0 and k >= 2:
            task[-1] = task[0] * rng.uniform(-2.0, 2.0)
        elif i % 4 == 1 and k >= 2:
            nudge = rng.normal(size=m) * 10.0 ** rng.uniform(-9, -3)
            task[-1] = task[0] + nudge * np.abs(task[0]).max()
        tasks.append(task)
    return tasks


def _svd_of_any_shape(task: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(U (k, r), s (r,), Vt (r, m)) of a task (k, m) from ``jacobi_svd``."""
    if task.shape[0] >= task.shape[1]:
        left, s, right = jacobi_svd(task.copy())
        return left, s, right.T
    left, s, right = jacobi_svd(task.T.copy())
    return right, s, left.T


def test_singular_values_and_factors_match_lapack_to_a_few_ulps() -> None:
    for task in _random_tasks(3000, seed=5):
        tall = task if task.shape[0] >= task.shape[1] else task.T.copy()
        left, s, right = jacobi_svd(tall.copy())
        reference = np.linalg.svd(task, compute_uv=False)
        scale = reference[0]
        assert s.shape == reference.shape
        assert np.all(np.diff(s) <= 0.0), "descending"
        np.testing.assert_allclose(s, reference, rtol=0, atol=16 * EPS * scale)
        np.testing.assert_allclose(left * s @ right.T, tall, rtol=0, atol=16 * EPS * scale)
        np.testing.assert_allclose(right.T @ right, np.eye(s.size), atol=16 * EPS)
        kept = s > 1e-12 * scale  # the columns of Q that belong to a non-zero singular value
        np.testing.assert_allclose(left[:, kept].T @ left[:, kept], np.eye(kept.sum()),
                                   atol=1e-10)
        np.testing.assert_array_equal(left[:, s == 0.0], 0.0)


def test_pseudo_inverse_matches_numpy_pinv_and_the_penrose_condition() -> None:
    for task in _random_tasks(3000, seed=6):
        inverse, s, rank, damped, condition = svd_pseudo_inverse(task, 1e-6, 0.0)
        reference = np.linalg.pinv(task, rcond=1e-6)
        assert condition == pytest.approx(min(s[0] / s[-1], 1e16) if s[-1] > 0 else 1e16)
        condition = s[0] / s[rank - 1]
        size = np.abs(reference).max()
        np.testing.assert_allclose(inverse, reference, rtol=0, atol=64 * EPS * condition * size)
        u, sv, vt = np.linalg.svd(task, full_matrices=False)
        truncated = u[:, :rank] * sv[:rank] @ vt[:rank]  # what J J^+ J is once ranks drop
        np.testing.assert_allclose(task @ inverse @ task, truncated,
                                   atol=1e-9 * np.abs(task).max())
        assert rank == np.linalg.matrix_rank(task, tol=1e-6 * s[0])
        assert not damped


@pytest.mark.parametrize(
    "task",
    [
        np.zeros((3, 3)),
        np.array([[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 1.0]]),  # rows 1, 2 parallel
        np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 2.0]]),  # a zero column
        np.array([[1.0, 1.0, 1.0]]),
        np.array([[3.0, 0.0], [0.0, 3.0], [0.0, 0.0]]),  # equal singular values
        np.eye(3)[:, :2].copy(),
    ],
)
def test_exactly_rank_deficient_and_degenerate_tasks(task: np.ndarray) -> None:
    u, s, vt = _svd_of_any_shape(task)
    np.testing.assert_allclose(s, np.linalg.svd(task, compute_uv=False), atol=1e-15)
    np.testing.assert_allclose(u * s @ vt, task, atol=1e-15)
    inverse, _, rank, _, _ = svd_pseudo_inverse(task.copy(), 1e-6, 0.0)
    np.testing.assert_allclose(inverse, np.linalg.pinv(task, rcond=1e-6), atol=1e-14)
    assert rank == np.linalg.matrix_rank(task)


def test_damped_inverse_uses_every_singular_value() -> None:
    task = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 1e-4]])
    inverse, _, rank, damped, _ = svd_pseudo_inverse(task, 1e-6, 0.02)
    u, reference, vt = np.linalg.svd(task)
    expected = vt.T @ np.diag(reference / (reference**2 + 0.02**2)) @ u.T
    assert damped and rank == 3
    np.testing.assert_allclose(inverse, expected, atol=1e-12)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_task_is_refused_with_a_project_error(bad: float) -> None:
    task = np.eye(3)
    task[1, 2] = bad
    with pytest.raises(ControlError, match="finite"):
        pseudo_inverse(task)


def test_a_zero_or_repeated_row_converges_in_a_few_sweeps() -> None:
    """A source at end-fire (tau clamped to +-A) gives a zero row of J, two tracks on one tau
    two equal rows: the column left with rounding noise must not be rotated for ever."""
    rng = np.random.default_rng(7)
    max_tau = 6e-4
    for i in range(3000):
        n = int(rng.integers(3, 9))
        tau = rng.uniform(-max_tau, max_tau, size=n)
        if i % 2:
            tau[0] = max_tau
        else:
            tau[1] = tau[0]
        task = tau_rows(tau, rng.uniform(0.5, 3.0, size=n), max_tau) / max_tau
        q = task.copy()
        assert orthogonalise(q, np.eye(3)) <= 8
        _, s, _ = jacobi_svd(task)
        reference = np.linalg.svd(task, compute_uv=False)
        np.testing.assert_allclose(s, reference, rtol=0, atol=16 * EPS * reference[0])


@pytest.mark.parametrize("scale", [1e300, 1e155, 1e-155, 1e-300, 7 * 5e-324])
def test_any_finite_scale_gives_the_singular_values_of_numpy(scale: float) -> None:
    rng = np.random.default_rng(8)
    for task in (np.eye(3) * scale, rng.normal(size=(8, 3)) * scale):
        _, s, _ = jacobi_svd(task)
        reference = np.linalg.svd(task, compute_uv=False)
        assert np.all(np.isfinite(s))
        np.testing.assert_allclose(s, reference, rtol=1e-15 * 16 if scale > 1e-300 else 1e-6)


def test_damped_inverse_keeps_the_values_under_the_rank_threshold() -> None:
    task = np.diag([1.0, 0.5, 1e-8])  # the last below 1e-6 x the largest: rank 2
    inverse, _, rank, damped, _ = svd_pseudo_inverse(task, 1e-6, 0.02)
    assert damped and rank == 2
    expected = np.diag(np.diag(task) / (np.diag(task) ** 2 + 0.02**2))
    np.testing.assert_allclose(inverse, expected, rtol=1e-14, atol=0)

"""The pseudo-inverse of a small task matrix, compiled with numba.

A task has a few rows (one per source) and two or three columns (the DOF): numpy's SVD and the
handful of array operations around it cost ~20 us per hop to dispatch, for a computation of a
few hundred flops. One compiled call does the SVD (LAPACK, as numpy's) and the inversion.
``warm_up()`` compiles it (or loads it from the cache) before a real-time loop starts.
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@numba.njit(cache=True, nogil=True)
def svd_pseudo_inverse(
    task: FloatArray, rank_tolerance: float, damping: float
) -> tuple[FloatArray, FloatArray, int, bool]:
    """(J^+ (m, k), singular values (r,) descending, rank, damped) of a finite task J (k, m).

    Singular values below rank_tolerance x the largest count as zero; when the smallest is
    below ``damping``, every one is inverted as s / (s^2 + damping^2) (damped least squares).
    """
    u, s, vt = np.linalg.svd(task, full_matrices=False)
    threshold = rank_tolerance * s[0]
    damped = s[s.size - 1] < damping
    inverse = np.empty(s.size)
    rank = 0
    for i in range(s.size):
        if s[i] > threshold:
            rank += 1
        if damped:
            inverse[i] = s[i] / (s[i] * s[i] + damping * damping)
        else:
            inverse[i] = 1.0 / s[i] if s[i] > threshold else 0.0
    return (vt.T * inverse) @ u.T, s, rank, damped


def warm_up() -> None:
    """Compile (or load from the cache) the kernel, for the shapes a task can have."""
    for columns in (3, 2):
        svd_pseudo_inverse(np.eye(3)[:, :columns].copy(), 1e-6, 0.0)

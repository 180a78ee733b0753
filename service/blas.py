"""BLAS threads: one per process, set before numpy loads (a user's own setting wins).

The pipeline and the campaign workers bring their own parallelism; OpenBLAS's workers, one per
core, only compete with them. At 48 kHz the GCC lag-basis product (5.8 MB per hop) is large
enough for OpenBLAS to use them: 14 Fig. 4 runs in 2 workers took 38.6 s instead of 18.2 s on
2 cores, and one process alone 3.11 s instead of 2.73 s (10.0 s of CPU instead of 5.2 s).
This module imports nothing that loads numpy.
"""

from __future__ import annotations

import os

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def default_to_one_blas_thread() -> list[str]:
    """Set each BLAS thread variable that is not set to 1; the names it set."""
    added = [name for name in BLAS_THREAD_VARIABLES if name not in os.environ]
    os.environ.update(dict.fromkeys(added, "1"))
    return added

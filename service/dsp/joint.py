"""Joint refinement of PHAT peaks known to be sources: remove the bias each lobe puts on the
others.

With G = <X2 X1*> / <|X1||X2|>, sources at lags tau_q give R(tau) ~ sum_q a_q K(tau - tau_q),
K(x) = mean_k cos(w_k x) (``service.dsp.lobe``). The amplitudes solve K(tau_p - tau_q) a =
heights; each observed peak then moves to where its own term alone would peak:
tau_p = obs_p + sum_{q != p} a_q K'(obs_p - tau_q) / (a_p K''(0)).

The lobe is looked up by linear interpolation of its uniform table and the small system
solved by elimination, in one compiled call (``compiled.joint_refine``): for two to six peaks
the cost was that of the Python around the arithmetic.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from service.dsp.compiled import joint_refine

FloatArray = npt.NDArray[np.float64]

_PASSES = 2
_MIN_GAP_SAMPLES = 1.5  # merged main lobes below this: the model does not hold
_MAX_SHIFT_SAMPLES = 0.25  # sidelobe biases are a fraction of a sample


class JointTables(NamedTuple):
    """``joint_refine``'s arguments after the peaks, as one argument of compiled callers
    (``JointRefiner.tables``): the lobe tables kv, kd on x0 + i / per [s], k2 [1/s^2], the
    reach and the largest shift [s], the sample rate [Hz], the smallest gap [samples] and the
    passes."""

    x0: float
    per: float
    kv: FloatArray
    kd: FloatArray
    k2: float
    reach: float
    cap: float
    sample_rate: float
    min_gap_samples: float
    passes: int


class JointRefiner:
    """Joint refinement for one front-end's band and lag reach.

    kx (m,) uniform lags [s], kv (m,) K(kx), kd (m,) K'(kx) [1/s]: the shared lobe tables;
    k2 = K''(0) [1/s^2]; reach [s]: refined lags are clamped to +-reach.
    """

    def __init__(self, kx: FloatArray, kv: FloatArray, kd: FloatArray, k2: float,
                 reach: float, sample_rate: int) -> None:
        self._kv, self._kd = kv, kd
        self._x0 = float(kx[0])
        self._per_s = (kx.size - 1) / float(kx[-1] - kx[0])
        self._k2 = float(k2)
        self._reach = float(reach)
        self._rate = float(sample_rate)
        self._cap = _MAX_SHIFT_SAMPLES / sample_rate

    def tables(self) -> JointTables:
        """What ``refine`` passes to the compiled refinement besides the peaks."""
        return JointTables(self._x0, self._per_s, self._kv, self._kd, self._k2, self._reach,
                           self._cap, self._rate, _MIN_GAP_SAMPLES, _PASSES)

    def refine(self, taus: FloatArray, heights: FloatArray) -> tuple[FloatArray, FloatArray]:
        """taus (k,) [s], heights (k,) -> refined taus (k,) [s], amplitudes (k,).

        Unchanged when fewer than two peaks, when two are within 1.5 samples, or when the
        amplitudes are not all positive; shifts are at most 0.25 sample.
        """
        return joint_refine(np.asarray(taus, dtype=float), np.asarray(heights, dtype=float),
                            self._x0, self._per_s, self._kv, self._kd, self._k2, self._reach,
                            self._cap, self._rate, _MIN_GAP_SAMPLES, _PASSES)

"""Joint refinement of PHAT peaks known to be sources: remove the bias each kernel puts on the
others.

With G = <X2 X1*> / <|X1||X2|>, sources at lags tau_q give R(tau) ~ sum_q a_q K(tau - tau_q),
K(x) = mean_k cos(w_k x) (``service.dsp.kernel``). The amplitudes solve K(tau_p - tau_q) a =
heights; each observed peak then moves to where its own term alone would peak:
tau_p = obs_p + sum_{q != p} a_q K'(obs_p - tau_q) / (a_p K''(0)).

Two or three peaks (the usual case) are refined with plain floats: the kernel looked up by
linear interpolation of its uniform table and the 2x2 / 3x3 system solved by Cramer's rule,
~4x cheaper than the same steps in numpy for such small arrays.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

_PASSES = 2
_MIN_GAP_SAMPLES = 1.5  # merged main lobes below this: the model does not hold
_MAX_SHIFT_SAMPLES = 0.25  # sidelobe biases are a fraction of a sample
_SINGULAR = 1e-12  # |det| of a kernel matrix (unit diagonal) below this: no refinement


class JointRefiner:
    """Joint refinement for one front-end's band and lag reach.

    kx (m,) uniform lags [s], kv (m,) K(kx), kd (m,) K'(kx) [1/s]: the shared kernel tables;
    k2 = K''(0) [1/s^2]; reach [s]: refined lags are clamped to +-reach.
    """

    def __init__(self, kx: FloatArray, kv: FloatArray, kd: FloatArray, k2: float,
                 reach: float, sample_rate: int) -> None:
        self._kx, self._kv, self._kd = kx, kv, kd
        self._x0 = float(kx[0])
        self._last = int(kx.size) - 1
        self._per_s = self._last / float(kx[-1] - kx[0])
        self._v, self._d = kv.tolist(), kd.tolist()
        self._k2 = float(k2)
        self._reach = float(reach)
        self._rate = float(sample_rate)
        self._cap = _MAX_SHIFT_SAMPLES / sample_rate

    def refine(self, taus: FloatArray, heights: FloatArray) -> tuple[FloatArray, FloatArray]:
        """taus (k,) [s], heights (k,) -> refined taus (k,) [s], amplitudes (k,).

        Unchanged when fewer than two peaks, when two are within 1.5 samples, or when the
        amplitudes are not all positive; shifts are at most 0.25 sample.
        """
        if taus.size < 2:
            return taus, heights
        t = taus.tolist()
        gap = min([1.0] + [abs(a - b) for i, a in enumerate(t) for b in t[i + 1 :]])  # [s]
        if gap * self._rate < _MIN_GAP_SAMPLES:
            return taus, heights
        if len(t) <= 3:
            return self._refine_small(t, taus, heights)
        return self._refine_many(taus, heights)

    def _kernel_rows(self, t: list[float], est: list[float]) -> tuple[list, list]:
        """K(t_p - est_q) and K'(t_p - est_q) as nested lists, by linear interpolation of the
        uniform tables (clamped at the ends); inlined: this runs 18 times per hop."""
        x0, per, last, v, d = self._x0, self._per_s, self._last, self._v, self._d
        kv_rows, kd_rows = [], []
        for tp in t:
            kv_row, kd_row = [], []
            for eq in est:
                pos = (tp - eq - x0) * per
                if 0.0 <= pos < last:
                    i = int(pos)
                    f = pos - i
                else:  # beyond the table: its end value
                    i, f = (0, 0.0) if pos < 0.0 else (last - 1, 1.0)
                kv_row.append(v[i] + f * (v[i + 1] - v[i]))
                kd_row.append(d[i] + f * (d[i + 1] - d[i]))
            kv_rows.append(kv_row)
            kd_rows.append(kd_row)
        return kv_rows, kd_rows

    def _refine_small(self, t: list[float], taus: FloatArray,
                      heights: FloatArray) -> tuple[FloatArray, FloatArray]:
        h = heights.tolist()
        est, amp, cap, k2 = t, h, self._cap, self._k2
        for _ in range(_PASSES):
            kv_rows, kd_rows = self._kernel_rows(t, est)
            solved = _solve_small(kv_rows, h)
            if solved is None or min(solved) <= 0:
                return taus, heights
            amp = solved
            new = []
            for p, row in enumerate(kd_rows):
                pull = 0.0
                for q, slope in enumerate(row):
                    if q != p:
                        pull += slope * amp[q]
                new.append(t[p] + min(max(pull / (amp[p] * k2), -cap), cap))
            est = new
        reach = self._reach
        return np.array([min(max(e, -reach), reach) for e in est]), np.array(amp)

    def _refine_many(self, taus: FloatArray,
                     heights: FloatArray) -> tuple[FloatArray, FloatArray]:
        est, amp, col = taus, heights, taus[:, None]
        for _ in range(_PASSES):
            diff = col - est
            try:
                amp = np.linalg.solve(np.interp(diff, self._kx, self._kv), heights)
            except np.linalg.LinAlgError:
                return taus, heights
            if any(a <= 0 for a in amp.tolist()):
                return taus, heights
            slope = np.interp(diff, self._kx, self._kd) * amp
            slope.ravel()[:: taus.size + 1] = 0.0  # no self term
            shift = slope.sum(axis=1) / (amp * self._k2)
            est = taus + np.minimum(np.maximum(shift, -self._cap), self._cap)
        return np.minimum(np.maximum(est, -self._reach), self._reach), amp


def _solve_small(m: list[list[float]], b: list[float]) -> list[float] | None:
    """x with m x = b for a 2x2 or 3x3 m (Cramer's rule), None when m is singular."""
    if len(b) == 2:
        (a, c), (d, e) = m
        det = a * e - c * d
        if abs(det) < _SINGULAR:
            return None
        return [(b[0] * e - c * b[1]) / det, (a * b[1] - d * b[0]) / det]
    (a, c, d), (e, f, g), (h, i, j) = m
    co0, co1, co2 = f * j - g * i, g * h - e * j, e * i - f * h  # cofactors of row 0
    det = a * co0 + c * co1 + d * co2
    if abs(det) < _SINGULAR:
        return None
    x, y, z = b
    return [
        (x * co0 + c * (g * z - y * j) + d * (y * i - f * z)) / det,
        (a * (y * j - g * z) + x * co1 + d * (e * z - y * h)) / det,
        (a * (f * z - y * i) + c * (y * h - e * z) + x * co2) / det,
    ]

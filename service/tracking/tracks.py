"""The sources' Kalman tracks on (tau, b) with tau_dot = u + b, as rows of one float array.

u [s/s] is the rate predicted from the commanded motion (tau_rate = J_tau u of the control loop,
0 when not given) and b [s/s] the rate the motion input does not explain (the whole rate when no
input is given). A GCC estimate averaged over a window and over past hops sees tau as it was
``lag`` seconds ago. The known part of that delay is compensated, z + lag u = tau + noise, so
the track refers to the last sample of the window. The unexplained rate b is left out on
purpose: in the measurement matrix (H = [1, -lag], lags up to ~0.3 s) it lets tau and b drift
together (measured: a source lost at RT60 300 ms); as a known correction z + lag b it turns
reverberant wander into drift when the array is still (measured: 99 % -> 86 % of hops at
RT60 300 ms without tau_rate). The front-end shortens its averaging when tracks move instead.

A track is a row of ``tracks`` (n, N_COLUMNS) float64 (its columns below); the tracker's
settings are one float64 vector (``parameters``): compiled functions take plain arrays, and a
hop passes two of them instead of a dozen objects. Units: tau [s], b [s/s], variances [s^2].
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from service.messages import TrackState
from service.tracking.config import TrackerConfig

FloatArray = npt.NDArray[np.float64]

# columns of a track row: tau [s], b [s/s], covariance of (tau, b) p00 [s^2], p01 [s^2/s],
# p11 [s^2/s^2], state code, started (1.0 / 0.0), time since the last update [s], and the
# confidence of the last update in [0, 1]
TAU, BIAS, P00, P01, P11, STATE, STARTED, COAST, CONF = range(9)
N_COLUMNS = 9
TRACKING, COASTING, LOST = 0.0, 1.0, 2.0  # STATE codes, in the order of STATES
STATES = (TrackState.TRACKING, TrackState.COASTING, TrackState.LOST)

# entries of the parameter vector (``parameters``: the ``TrackerConfig`` fields of the same
# meaning, and the tau reach of the pair [s] and the front-end's minimum peak separation [s])
(RATE_NOISE_FREE, RATE_NOISE_AIDED, TAU_NOISE, MEAS_STD, FULL_HEIGHT, MIN_HEIGHT, MIN_RELATIVE,
 MIN_RELATIVE_CLEANED, GATE_SIGMAS, GATE_MIN, GATE_MAX, MERGE_SEP, INTERFERENCE_SEP, INFLATION,
 LIKELIHOOD_COST, SIGNATURE_WEIGHT, INIT_STD, INIT_RATE_STD, MAX_RATE, LOST_AFTER,
 MERGED_LOST_AFTER, REACQUIRE_HEIGHT, REACQUIRE_RELATIVE, MIN_SEPARATION, REACH) = range(25)


def parameters(cfg: TrackerConfig, reach_s: float, min_separation_s: float) -> FloatArray:
    """The tracker's settings as the compiled functions take them (indices above)."""
    return np.array([
        cfg.rate_noise_free, cfg.rate_noise_aided, cfg.tau_noise, cfg.measurement_std_s,
        cfg.full_confidence_height, cfg.min_height, cfg.min_relative_height,
        cfg.min_relative_height_cleaned, cfg.gate_sigmas, cfg.gate_min_s, cfg.gate_max_s,
        cfg.merge_separation_s, cfg.interference_separation_s, cfg.interference_inflation,
        float(cfg.likelihood_cost), cfg.signature_weight, cfg.init_std_s, cfg.init_rate_std,
        cfg.max_rate, cfg.lost_after_s, cfg.merged_lost_after_s, cfg.reacquire_height,
        cfg.reacquire_relative, min_separation_s, reach_s,
    ], dtype=np.float64)


@numba.njit(cache=True, nogil=True)
def start(row: FloatArray, tau: float, tau_std: float, par: FloatArray) -> None:
    """(Re)start a track at ``tau`` [s] with std ``tau_std`` [s] and zero b (std
    ``init_rate_std``); COASTING with confidence 0 until its first update."""
    reach, rate_std = par[REACH], par[INIT_RATE_STD]
    row[TAU], row[BIAS] = min(max(tau, -reach), reach), 0.0
    row[P00], row[P01], row[P11] = tau_std * tau_std, 0.0, rate_std * rate_std
    row[STATE], row[STARTED], row[COAST], row[CONF] = COASTING, 1.0, 0.0, 0.0


@numba.njit(cache=True, nogil=True)
def measurement_var(height: float, par: FloatArray) -> float:
    """Measurement variance [s^2] of a peak of this height (lower: less trusted)."""
    quality = min(1.0, max(0.25, height / par[FULL_HEIGHT]))
    return (par[MEAS_STD] / quality) ** 2


@numba.njit(cache=True, nogil=True)
def is_live(row: FloatArray) -> bool:
    """Started and not lost."""
    return row[STARTED] != 0.0 and row[STATE] != LOST


@numba.njit(cache=True, nogil=True)
def predict(row: FloatArray, dt: float, u: float, known: bool, par: FloatArray) -> None:
    """Propagate by ``dt`` [s] with input rate ``u`` [s/s] (``known``: given; white-acceleration
    noise).

    A given rate of exactly 0 says the array is commanded still: a track without a measurement
    (not TRACKING) then coasts with b = 0, static sources do not move. Without this a track
    coasting through a hold drifted on the b it learnt while moving — b absorbs the motion
    prior's error, e.g. the desired distances in J_tau — onto another source (Fig. 4 run 76 at
    gamma 0.9 with L(s, ell*): 250 us in 2 s of HOLD, the identities swapped). A track with
    measurements keeps its b (they correct it): resetting every track's b and its variance lost
    three other Fig. 4 runs with L(s, ell)."""
    if known and u == 0.0 and row[STATE] != TRACKING:
        row[BIAS] = 0.0
    if row[STARTED] == 0.0 or dt <= 0.0:
        return
    noise = par[RATE_NOISE_AIDED] if known else par[RATE_NOISE_FREE]
    reach, q, tau_noise = par[REACH], noise * noise, par[TAU_NOISE]
    row[TAU] = min(max(row[TAU] + dt * (u + row[BIAS]), -reach), reach)
    p00 = row[P00] + 2.0 * dt * row[P01] + dt * dt * row[P11]
    row[P00] = p00 + q * dt ** 3 / 3.0 + tau_noise * tau_noise * dt
    row[P01] = row[P01] + dt * row[P11] + q * dt * dt / 2.0
    row[P11] = row[P11] + q * dt
    row[COAST] += dt


@numba.njit(cache=True, nogil=True)
def update(row: FloatArray, z: float, height: float, lag: float, u: float, inflation: float,
           start_std: float, par: FloatArray) -> float:
    """Kalman update with the peak (z [s], ``height``) seen ``lag`` [s] in the past at input
    rate ``u`` [s/s], its variance times ``inflation``; a track that never started starts at z
    with std ``start_std`` [s] first. TRACKING from now on; returns its confidence."""
    if row[STARTED] == 0.0:
        start(row, z, start_std, par)
    r = measurement_var(height, par) * inflation
    y, s = z + lag * u - row[TAU], row[P00] + r
    k0, k1 = row[P00] / s, row[P01] / s
    reach, max_rate = par[REACH], par[MAX_RATE]
    row[TAU] = min(max(row[TAU] + k0 * y, -reach), reach)
    row[BIAS] = min(max(row[BIAS] + k1 * y, -max_rate), max_rate)
    row[P00] -= k0 * k0 * s
    row[P01] -= k0 * k1 * s
    row[P11] -= k1 * k1 * s
    row[COAST], row[STATE] = 0.0, TRACKING
    row[CONF] = min(1.0, max(0.0, height / par[FULL_HEIGHT]))
    return row[CONF]


@numba.njit(cache=True, nogil=True)
def coast(row: FloatArray, merged: bool, valid: bool, par: FloatArray) -> float:
    """A track that took no peak this hop: COASTING while its coast lasts ``lost_after_s``
    (``merged_lost_after_s`` when ``merged``, see ``association.merged_and_heard``), else LOST.
    Returns its confidence for the hop: the last one fading to 0 over ``lost_after_s``, 0 on a
    hop that is not ``valid``."""
    lost_after = par[LOST_AFTER]
    limit = max(lost_after, par[MERGED_LOST_AFTER]) if merged else lost_after
    if row[STARTED] != 0.0 and row[COAST] <= limit and row[STATE] != LOST:
        row[STATE] = COASTING
        return row[CONF] * max(0.0, 1.0 - row[COAST] / lost_after) if valid else 0.0
    row[STATE] = LOST
    return 0.0


@numba.njit(cache=True, nogil=True)
def near_a_live_track(tracks: FloatArray, separation_s: float) -> npt.NDArray[np.bool_]:
    """(n,) per track: another live track is within ``separation_s`` [s] of its tau."""
    n = tracks.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        for j in range(n):
            if j != i and is_live(tracks[j]) and \
                    abs(tracks[j, TAU] - tracks[i, TAU]) < separation_s:
                out[i] = True
                break
    return out


@numba.njit(cache=True, nogil=True)
def message(row: FloatArray, confidence: float, par: FloatArray, out: FloatArray) -> None:
    """``out`` (4,) = the track's message: tau [s], its std [s], the confidence (0 when
    LOST), the state code; never NaN (a never-started track reports tau 0)."""
    std = math.sqrt(max(row[P00], 0.0))
    out[0] = row[TAU] if math.isfinite(row[TAU]) else 0.0
    out[1] = std if math.isfinite(std) else par[REACH]
    out[2] = 0.0 if row[STATE] == LOST else min(1.0, max(0.0, confidence))
    out[3] = row[STATE]

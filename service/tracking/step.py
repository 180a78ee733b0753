"""One tracking hop of the identified mode in two compiled calls (``TdoaTracker._track_hop``).

With three or four tracks the Python around the arithmetic (a dozen method calls per track,
list building, three crowding and merging passes) cost more than the front-end's lag curve.
Here the tracks are packed into one (n, N_COLUMNS) float array and a hop is:

1. ``predict_and_associate``: every track's prediction (``Track.hold_still``,
   ``Track.predict``), the association (``compiled.associate_peaks``), the crowding factor
   (``tracks.crowding``) and the merged flags (``tracks.merged_and_heard``);
2. the joint refinement of the picked peaks, in Python (the front-end's ``deflate``);
3. ``update_and_coast``: the Kalman update of the tracks that took a peak, the coasting or
   loss of the others (``tracks.coast``) and the values of their messages (``Track.message``).

The arithmetic is that of ``tracks`` operation for operation, so the results are the same to
the bit: no reordered sums, no fused multiply-adds (no fastmath), powers as ``math.pow`` like
Python's ``**``, and ``min`` / ``max`` with Python's argument order (``_first_unless_below``).
Units are those of ``tracks`` (tau [s], variances [s^2], rates [s/s]).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numba
import numpy as np
import numpy.typing as npt

from service.messages import SourceTdoa, TrackState
from service.tracking.association import _limits_of
from service.tracking.compiled import AssociationLimits, associate_peaks, measurement_var
from service.tracking.tracks import Track

if TYPE_CHECKING:
    from service.dsp.gcc_phat import GccResult
    from service.tracking.config import TrackerConfig

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]

# columns of the packed tracks (n, N_COLUMNS): the fields of ``Track``
TAU, BIAS, P00, P01, P11, STATE, STARTED, COAST, CONF, REACH = range(10)
N_COLUMNS = 10
TRACKING, COASTING, LOST = 0.0, 1.0, 2.0  # STATE codes (``TrackState``)
U, CROWD, MERGED, PICKED_TAU, PICKED_HEIGHT = range(5)  # rows of the hop's scratch
N_SCRATCH = 5
N_OUT = 6  # columns of the hop's output

# entries of the parameter vector (``TrackerConfig``), see ``step_parameters``
(RATE_NOISE_FREE, RATE_NOISE_AIDED, TAU_NOISE, MEAS_STD, FULL_HEIGHT, INTERFERENCE_SEP,
 INFLATION, INIT_STD, INIT_RATE_STD, MAX_RATE, LOST_AFTER, MERGED_LOST_AFTER, MIN_HEIGHT,
 MERGE_SEP) = range(14)


@numba.njit(cache=True, nogil=True)
def _first_unless_below(a: float, b: float) -> float:
    """Python's ``min(a, b)``: ``a`` unless ``b < a`` (the same result for NaN and -0.0)."""
    return b if b < a else a


@numba.njit(cache=True, nogil=True)
def _first_unless_above(a: float, b: float) -> float:
    """Python's ``max(a, b)``: ``a`` unless ``b > a``."""
    return b if b > a else a


@numba.njit(cache=True, nogil=True)
def _clamped(x: float, bound: float) -> float:
    """Python's ``max(-bound, min(bound, x))``."""
    return _first_unless_above(-bound, _first_unless_below(bound, x))


@numba.njit(cache=True, nogil=True)
def _predict(row: FloatArray, dt: float, u: float, known: bool, par: FloatArray) -> None:
    """``Track.hold_still`` (given rate exactly 0, not tracking) then ``Track.predict``."""
    noise = par[RATE_NOISE_AIDED] if known else par[RATE_NOISE_FREE]
    if known and u == 0.0 and row[STATE] != TRACKING:
        row[BIAS] = 0.0
    if row[STARTED] == 0.0 or dt <= 0.0:
        return
    row[TAU] = _clamped(row[TAU] + dt * (u + row[BIAS]), row[REACH])
    q = noise * noise
    tau_noise = par[TAU_NOISE]
    p00 = row[P00] + 2 * dt * row[P01] + dt * dt * row[P11]
    row[P00] = p00 + q * math.pow(dt, 3.0) / 3 + tau_noise * tau_noise * dt
    row[P01] = row[P01] + dt * row[P11] + q * dt * dt / 2
    row[P11] = row[P11] + q * dt
    row[COAST] += dt


@numba.njit(cache=True, nogil=True)
def _near_a_live_track(tracks: FloatArray, separation_s: float, out: BoolArray) -> None:
    """``tracks._near_a_live_track`` into ``out`` (n,)."""
    n = tracks.shape[0]
    for i in range(n):
        out[i] = False
        for j in range(n):
            live = tracks[j, STARTED] != 0.0 and tracks[j, STATE] != LOST
            if live and j != i and abs(tracks[j, TAU] - tracks[i, TAU]) < separation_s:
                out[i] = True
                break


@numba.njit(cache=True, nogil=True)
def _associate(tracks: FloatArray, u: FloatArray, taus: FloatArray, heights: FloatArray,
               bands: FloatArray, lag_s: float, profiles: FloatArray, limits: FloatArray,
               use_best: bool) -> IntArray:
    """``association.associate_identified`` on the packed tracks: peak index or -1 (n,)."""
    n = tracks.shape[0]
    tau, p00 = tracks[:, TAU].copy(), tracks[:, P00].copy()
    started = np.empty(n, dtype=np.bool_)
    live = np.empty(n, dtype=np.bool_)
    for i in range(n):
        started[i] = tracks[i, STARTED] != 0.0
        live[i] = started[i] and tracks[i, STATE] != LOST
    lim = AssociationLimits(limits[0], limits[1], limits[2], limits[3], limits[4], limits[5],
                            limits[6], limits[7], limits[8], limits[9], limits[10], limits[11])
    return associate_peaks(taus, heights, bands, lag_s, tau, p00, started, live, u, profiles,
                           lim, use_best)


@numba.njit(cache=True, nogil=True)
def predict_and_associate(tracks: FloatArray, dt: float, rate: FloatArray, valid: bool,
                          taus: FloatArray, heights: FloatArray, bands: FloatArray,
                          lag_s: float, profiles: FloatArray, limits: FloatArray,
                          use_best: bool, par: FloatArray, picks: IntArray,
                          scratch: FloatArray) -> int:
    """Step 1 of the hop (module docstring): predicts ``tracks`` (n, N_COLUMNS) in place by
    ``dt`` [s] at the given tau rates ``rate`` (n,) [s/s] (non-finite: not known); ``picks``
    (n,) gets the peak of ``taus`` / ``heights`` (k,) each track takes, -1 for none (all -1 on
    a hop that is not ``valid``). ``limits``: the hop's ``AssociationLimits`` as a vector.
    ``scratch`` (N_SCRATCH, n) gets the rates, the crowding factors, the merged flags and the
    picked peaks' tau and height in track order; returns how many tracks took one."""
    n = tracks.shape[0]
    u = scratch[U]
    for i in range(n):
        known = math.isfinite(rate[i])
        u[i] = rate[i] if known else 0.0
        _predict(tracks[i], dt, u[i], known, par)
    picks[:] = -1
    if valid and taus.size:
        picks[:] = _associate(tracks, u, taus, heights, bands, lag_s, profiles, limits, use_best)
    near = np.empty(n, dtype=np.bool_)
    _near_a_live_track(tracks, par[INTERFERENCE_SEP], near)
    count = 0
    for i in range(n):
        scratch[CROWD, i] = par[INFLATION] if near[i] else 1.0
        scratch[MERGED, i] = 0.0
        if picks[i] >= 0:
            scratch[PICKED_TAU, count] = taus[picks[i]]
            scratch[PICKED_HEIGHT, count] = heights[picks[i]]
            count += 1
    if valid and count < n:  # ``merged_and_heard`` (None when every track took a peak)
        _merged(tracks, rate, taus, heights, picks, par, near, scratch[MERGED])
    return count


@numba.njit(cache=True, nogil=True)
def _merged(tracks: FloatArray, rate: FloatArray, taus: FloatArray, heights: FloatArray,
            picks: IntArray, par: FloatArray, near: BoolArray, out: FloatArray) -> None:
    """``tracks.merged_and_heard`` as 1.0 / 0.0 into ``out`` (n,)."""
    sep = par[MERGE_SEP]
    _near_a_live_track(tracks, sep, near)
    for i in range(tracks.shape[0]):
        row = tracks[i]
        moving = math.isfinite(rate[i]) and rate[i] != 0.0
        if picks[i] >= 0 or not near[i] or not moving or row[STARTED] == 0.0 or row[STATE] == LOST:
            continue
        for j in range(taus.size):
            if heights[j] >= par[MIN_HEIGHT] and abs(taus[j] - row[TAU]) < sep:
                out[i] = 1.0
                break


@numba.njit(cache=True, nogil=True)
def _update(row: FloatArray, z: float, h: float, lag: float, u: float, crowd: float,
            par: FloatArray) -> float:
    """A track that took the peak (z [s], height h): ``Track.start`` if it never started,
    then ``Track.update``; its confidence."""
    if row[STARTED] == 0.0:
        std, rate_std = par[INIT_STD] * 4, par[INIT_RATE_STD]
        row[TAU] = _clamped(z, row[REACH])
        row[BIAS] = 0.0
        row[P00], row[P01], row[P11] = std * std, 0.0, rate_std * rate_std
        row[STARTED] = 1.0
        row[COAST] = 0.0
    r = measurement_var(h, par[MEAS_STD], par[FULL_HEIGHT]) * crowd
    y, s = z + lag * u - row[TAU], row[P00] + r
    k0 = row[P00] / s
    k1 = row[P01] / s
    row[TAU] = _clamped(row[TAU] + k0 * y, row[REACH])
    row[BIAS] = _clamped(row[BIAS] + k1 * y, par[MAX_RATE])
    row[P00] -= k0 * k0 * s
    row[P01] -= k0 * k1 * s
    row[P11] -= k1 * k1 * s
    row[COAST] = 0.0
    row[STATE] = TRACKING
    row[CONF] = _first_unless_below(1.0, _first_unless_above(0.0, h / par[FULL_HEIGHT]))
    return row[CONF]


@numba.njit(cache=True, nogil=True)
def _coast(row: FloatArray, merged: bool, valid: bool, par: FloatArray) -> float:
    """``tracks.coast``: COASTING or LOST; the confidence of the hop."""
    lost_after = par[LOST_AFTER]
    limit = _first_unless_above(lost_after, par[MERGED_LOST_AFTER]) if merged else lost_after
    if row[STARTED] != 0.0 and row[COAST] <= limit and row[STATE] != LOST:
        row[STATE] = COASTING
        fade = _first_unless_above(0.0, 1.0 - row[COAST] / lost_after)
        return row[CONF] * fade if valid else 0.0
    row[STATE] = LOST
    return 0.0


@numba.njit(cache=True, nogil=True)
def update_and_coast(tracks: FloatArray, picks: IntArray, heights: FloatArray, lag_s: float,
                     valid: bool, par: FloatArray, scratch: FloatArray, out: FloatArray) -> None:
    """Step 3 of the hop: a track that took peak ``picks[i]`` is updated with its tau in
    ``scratch[PICKED_TAU]`` (jointly refined or not), seen ``lag_s`` [s] ago; the others
    coast. ``out`` (n, N_OUT) gets each message's tau [s], std [s], confidence and state code
    (``Track.message``), the track's b [s/s] and 1.0 when it is live (started, not lost)."""
    count = 0
    for i in range(tracks.shape[0]):
        row = tracks[i]
        if picks[i] >= 0:
            z = scratch[PICKED_TAU, count]
            count += 1
            conf = _update(row, z, heights[picks[i]], lag_s, scratch[U, i], scratch[CROWD, i],
                           par)
        else:
            conf = _coast(row, scratch[MERGED, i] != 0.0, valid, par)
        std = math.sqrt(_first_unless_above(row[P00], 0.0))
        out[i, 0] = row[TAU] if math.isfinite(row[TAU]) else 0.0
        out[i, 1] = std if math.isfinite(std) else row[REACH]
        clipped = _first_unless_below(1.0, _first_unless_above(0.0, conf))
        out[i, 2] = 0.0 if row[STATE] == LOST else clipped
        out[i, 3] = row[STATE]
        out[i, 4] = row[BIAS]
        out[i, 5] = 1.0 if row[STARTED] != 0.0 and row[STATE] != LOST else 0.0


_STATES = (TrackState.TRACKING, TrackState.COASTING, TrackState.LOST)
_CODES = {state: float(code) for code, state in enumerate(_STATES)}
_NO_PROFILES = np.zeros((0, 1))
Refine = Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]


def step_parameters(cfg: TrackerConfig) -> FloatArray:
    """The configuration as the kernels' parameter vector (its entries: the names above)."""
    return np.array([
        cfg.rate_noise_free, cfg.rate_noise_aided, cfg.tau_noise, cfg.measurement_std_s,
        cfg.full_confidence_height, cfg.interference_separation_s, cfg.interference_inflation,
        cfg.init_std_s, cfg.init_rate_std, cfg.max_rate, cfg.lost_after_s,
        cfg.merged_lost_after_s, cfg.min_height, cfg.merge_separation_s,
    ], dtype=np.float64)


class StepTables(NamedTuple):
    """The kernels' parameters and buffers for a caller that runs them inside its own compiled
    hop (``fused``): ``step_parameters``, the limits of cleaned peaks, ``likelihood_cost``,
    and the picks (n,), scratch (N_SCRATCH, n) and messages (n, N_OUT) of ``CompiledStep``."""

    par: FloatArray
    limits: FloatArray
    use_best: bool
    picks: IntArray
    scratch: FloatArray
    out: FloatArray


class CompiledStep:
    """``TdoaTracker``'s tracking hop of the identified mode, on ``tracks`` (the tracker's).

    While it runs hop after hop the tracks' state lives in its packed array, not in the
    ``Track`` objects (packing them at every hop cost more than the kernels): ``release``
    writes it back before any other code reads or changes them.
    """

    def __init__(self, cfg: TrackerConfig, tracks: list[Track], min_separation_s: float) -> None:
        self._signatures = cfg.signature_weight > 0
        self._use_best = cfg.likelihood_cost
        self._tracks = tracks
        self._par = step_parameters(cfg)
        self._limits = {  # by GccResult.cleaned
            cleaned: np.array(_limits_of(cfg, cleaned, min_separation_s), dtype=np.float64)
            for cleaned in (False, True)
        }
        n = len(tracks)
        self._packed = np.zeros((n, N_COLUMNS))
        self._holds = False  # the packed array holds the tracks' state, the objects are stale
        self._picks = np.full(n, -1, dtype=np.intp)
        self._scratch = np.zeros((N_SCRATCH, n))
        self._out = np.zeros((n, N_OUT))  # the last hop's messages (``warm`` has its own)
        self._warm_out = np.zeros((n, N_OUT))
        self.tables = StepTables(self._par, self._limits[True], self._use_best, self._picks,
                                 self._scratch, self._out)

    def release(self) -> None:
        """The tracks' state back in the ``Track`` objects (they are current from now on)."""
        if not self._holds:
            return
        self._holds = False
        for t, row in zip(self._tracks, self._packed.tolist(), strict=True):
            t.tau, t.rate_bias, t.p00, t.p01, t.p11 = row[TAU], row[BIAS], row[P00], row[P01], \
                row[P11]
            t.state, t.started = _STATES[int(row[STATE])], row[STARTED] != 0.0
            t.coast_s, t.confidence = row[COAST], row[CONF]

    def live_biases(self) -> list[tuple[int, float]]:
        """(index, b [s/s]) of each live track (started, not lost)."""
        if self._holds:  # as the last hop left them (worked out here: few hops ask)
            return [(i, row[4]) for i, row in enumerate(self._out.tolist()) if row[5] != 0.0]
        lost = TrackState.LOST
        return [(i, t.rate_bias) for i, t in enumerate(self._tracks)
                if t.started and t.state is not lost]

    def run(self, result: GccResult, dt: float, rate: FloatArray, valid: bool,
            profiles: FloatArray | None, refine: Refine | None) -> list[SourceTdoa]:
        """One hop on ``result`` (``valid``: the frame was usable), the tracks predicted by
        ``dt`` [s] at the given rates ``rate`` (n,) [s/s] (non-finite: not known); ``refine``
        (``GccPhat.deflate``) refines the picked peaks jointly, None: not at all. Returns the
        tracks' messages."""
        self._hop(self.packed(), result, dt, rate, valid, profiles, refine, self._out)
        return self.messages()

    def packed(self) -> FloatArray:
        """The packed tracks (n, N_COLUMNS) that the kernels update, taken from the ``Track``
        objects first unless the array holds their state already."""
        if not self._holds:
            self._packed[:] = _packed(self._tracks)
            self._holds = True
        return self._packed

    def signature_profiles(self, profiles: FloatArray | None) -> FloatArray:
        """The profiles the association compares signatures with (none: an empty array)."""
        return profiles if profiles is not None and self._signatures else _NO_PROFILES

    def messages(self) -> list[SourceTdoa]:
        """The messages of the hop just run (``_out``)."""
        states, made = _STATES, SourceTdoa
        return [made(tau, std, conf, states[int(state)])
                for tau, std, conf, state, _, _ in self._out.tolist()]

    def warm(self, result: GccResult, rate: FloatArray, profiles: FloatArray | None,
             refine: Refine | None) -> None:
        """``run`` on ``result`` (``GccPhat.warm``'s) and a copy of the tracks, changing no
        state: the next hop finds the kernels in the caches (``TdoaTracker.warm``)."""
        copy = self._packed.copy() if self._holds else _packed(self._tracks)
        self._hop(copy, result, 0.0, rate, True, profiles, refine, self._warm_out)

    def _hop(self, packed: FloatArray, result: GccResult, dt: float, rate: FloatArray,
             valid: bool, profiles: FloatArray | None, refine: Refine | None,
             out: FloatArray) -> None:
        """The kernels and the joint refinement on ``packed``; the messages into ``out``."""
        scratch = self._scratch
        count = predict_and_associate(
            packed, dt, rate, valid, result.taus, result.heights, result.band_coherence,
            result.lag_s, self.signature_profiles(profiles),
            self._limits[result.cleaned], self._use_best, self._par, self._picks, scratch,
        )
        if refine is not None and count >= 2:  # ``association.jointly_refined``
            refined, _ = refine(scratch[PICKED_TAU, :count].copy(),
                                scratch[PICKED_HEIGHT, :count].copy())
            scratch[PICKED_TAU, :count] = refined
        update_and_coast(packed, self._picks, result.heights, result.lag_s, valid, self._par,
                         scratch, out)


def _packed(tracks: list[Track]) -> FloatArray:
    """(n, N_COLUMNS) rows of the tracks' fields."""
    return np.array([(t.tau, t.rate_bias, t.p00, t.p01, t.p11, _CODES[t.state],
                      1.0 if t.started else 0.0, t.coast_s, t.confidence, t.reach)
                     for t in tracks], dtype=np.float64)


def warm_up() -> None:
    """Compile (or load from the cache) both kernels for the types the tracker passes."""
    tracks = np.zeros((2, N_COLUMNS))
    tracks[:, REACH], tracks[:, STARTED], tracks[:, P00] = 1e-3, 1.0, 1e-10
    limits = np.array([0.05, 0.1, 5e-6, 0.3, 4.0, 2e-5, 6e-5, 0.0, 6e-5, 1e-5, 0.08, 0.5])
    picks, scratch = np.zeros(2, dtype=np.intp), np.zeros((N_SCRATCH, 2))
    heights = np.array([0.5, 0.2])
    predict_and_associate(tracks, 0.03, np.zeros(2), True, np.array([1e-4, -2e-4]), heights,
                          np.zeros((2, 3)), 0.07, np.zeros((0, 1)), limits, True, np.ones(14),
                          picks, scratch)
    update_and_coast(tracks, picks, heights, 0.07, True, np.ones(14), scratch,
                     np.zeros((2, N_OUT)))

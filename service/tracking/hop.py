"""One tracking hop, compiled: the peaks of a hop's GCC to the tracks' messages.

``track_hop`` is the hop of every tracking path: each track predicted (``tracks.predict``), the
peaks associated (``association``), the picked peaks refined jointly (``joint_refine``: each
source's correlation lobe biases the others'), each track updated or coasted, and the
messages' values written. ``pick_and_track`` runs it after the front-end's CLEAN and Newton
refinement on a lag curve, and ``average_and_track`` after the front-end's averaging and lag
curve too (the basis product): with a PHAT front-end with CLEAN a whole hop is then one
compiled call after the FFT (``TdoaTracker``). ``identification_hop`` is the hop of a source
playing alone. Tracks and settings as in ``tracks``; a message row is (tau [s], std [s],
confidence, state code, NIS, signature mismatch) (``tracks.message``).

The compiled functions take plain arrays and numbers: a hop's Python boxes a few arrays, not a
dozen objects (with three or four tracks, Python around the arithmetic would cost more than
the front-end's lag curve). The joint refinement's and the peak picking's tables come as
trailing arguments, one each: numba types a tuple argument in Python on every call, which
costs several times more for a namedtuple of arrays than for its fields passed one by one.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from service.dsp.compiled import clean_pick, joint_refine, lag_curve, phat_average, refine_peaks
from service.dsp.compiled import warm_up as compiled_warm_up
from service.dsp.joint import JointTables
from service.dsp.peaks import PeakTables
from service.dsp.ring_check import warm_up as check_warm_up
from service.tracking.association import (
    associate_banded,
    associate_shared,
    merged_and_heard,
    signature_mismatch,
)
from service.tracking.config import TrackerConfig
from service.tracking.tracks import (
    BIAS,
    INFLATION,
    INIT_STD,
    INTERFERENCE_SEP,
    MISMATCH,
    N_COLUMNS,
    N_MESSAGE,
    coast,
    is_live,
    message,
    near_a_live_track,
    parameters,
    predict,
    start,
    update,
)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
Float32Array = npt.NDArray[np.float32]
N_PEAK_TABLES = 14  # fields of ``dsp.peaks.PeakTables``, before those of ``dsp.joint.JointTables``


@numba.njit(cache=True, nogil=True)
def rate_hint(tracks: FloatArray, rate: FloatArray) -> float:
    """The largest expected |tau_dot| = |u + b| [s/s] of a live track, u the given rate
    ``rate`` (n,) (non-finite: not known, 0), which sets the front-end's averaging memory; NaN
    when there is no live track, or none is known and the largest is 0."""
    any_known, fastest = False, math.nan
    for i in range(tracks.shape[0]):
        known = math.isfinite(rate[i])
        any_known |= known
        if is_live(tracks[i]):
            value = abs((rate[i] if known else 0.0) + tracks[i, BIAS])
            fastest = value if math.isnan(fastest) else max(fastest, value)
    return fastest if any_known or fastest > 0 else math.nan


@numba.njit(cache=True, nogil=True)
def _track(tracks: FloatArray, dt: float, rate: FloatArray, valid: bool, taus: FloatArray,
           heights: FloatArray, bands: FloatArray, owner: IntArray, banded: bool, lag_s: float,
           cleaned: bool, profiles: FloatArray, par: FloatArray, out: FloatArray, joint: bool,
           jt: Any) -> None:
    """``track_hop``'s body, ``jt`` the joint refinement's tables as one tuple."""
    n = tracks.shape[0]
    u = np.empty(n)
    for i in range(n):
        known = math.isfinite(rate[i])
        u[i] = rate[i] if known else 0.0
        predict(tracks[i], dt, u[i], known, par)
    picks = np.full(n, -1, dtype=np.intp)
    if valid and taus.size:
        if banded:
            picks = associate_banded(tracks, u, taus, heights, owner, lag_s, cleaned, par)
        else:
            picks = associate_shared(tracks, u, taus, heights, bands, lag_s, cleaned, profiles,
                                     par)
    crowded = near_a_live_track(tracks, par[INTERFERENCE_SEP])
    taken = picks[picks >= 0]
    merged = np.zeros(n, dtype=np.bool_)
    if valid and not banded and taken.size < n:
        merged = merged_and_heard(tracks, picks, taus, heights, rate, par)
    z = taus[taken]
    if joint and taken.size >= 2:
        z, _ = joint_refine(z, heights[taken], *jt)
    count = 0
    for i in range(n):
        if picks[i] >= 0:
            inflation = par[INFLATION] if crowded[i] else 1.0
            conf = update(tracks[i], z[count], heights[picks[i]], lag_s, u[i], inflation,
                          4.0 * par[INIT_STD], par)
            if profiles.shape[0]:
                j = picks[i]
                tracks[i, MISMATCH] = signature_mismatch(bands[j:j + 1], profiles[i:i + 1])[0, 0]
            count += 1
        else:
            conf = coast(tracks[i], merged[i], valid, par)
        message(tracks[i], conf, par, out[i])


@numba.njit(cache=True, nogil=True)
def track_hop(tracks: FloatArray, dt: float, rate: FloatArray, valid: bool, taus: FloatArray,
              heights: FloatArray, bands: FloatArray, owner: IntArray, banded: bool,
              lag_s: float, cleaned: bool, profiles: FloatArray, par: FloatArray,
              out: FloatArray, joint: bool, *joint_tables: Any) -> None:
    """One hop of ``tracks`` (n, N_COLUMNS), in place: predicted by ``dt`` [s] at the given tau
    rates ``rate`` (n,) [s/s] (non-finite: not known), given the peaks ``taus`` [s],
    ``heights`` (k,) with band coherence ``bands`` (k, n_bands), seen ``lag_s`` [s] ago, on a
    ``valid`` frame (else no peaks: the tracks coast with confidence 0). ``banded``: peak j
    belongs to track ``owner[j]`` alone (``association.associate_banded``), else any track may
    take any (``associate_shared``, ``profiles`` (n, n_bands) or empty: the signatures);
    ``cleaned``: CLEAN picked them. ``joint``: the picked peaks are refined jointly with the
    front-end's ``joint_tables`` (``dsp.joint.JointTables``' fields) when two or more. The
    messages' values go to ``out`` (n, N_MESSAGE); a track's signature mismatch is that of the
    peak it took against its own profile (NaN without ``profiles``)."""
    _track(tracks, dt, rate, valid, taus, heights, bands, owner, banded, lag_s, cleaned,
           profiles, par, out, joint, joint_tables)


@numba.njit(cache=True, nogil=True)
def pick_and_track(curve: FloatArray, gv: Float32Array, with_bands: bool, tracks: FloatArray,
                   dt: float, rate: FloatArray, lag_s: float, profiles: FloatArray,
                   par: FloatArray, out: FloatArray, joint: bool, *tables: Any) -> None:
    """CLEAN on the lag curve ``curve`` and the Newton refinement of its peaks on the weighted
    cross-spectrum ``gv`` (as ``GccPhat.process_spectra``; ``with_bands``: with their band
    coherence), then ``track_hop`` on them (a valid frame). ``tables``: the fields of the
    front-end's ``PeakTables`` then of its ``JointTables``."""
    _pick_and_track(curve, gv, with_bands, tracks, dt, rate, lag_s, profiles, par, out, joint,
                    tables)


@numba.njit(cache=True, nogil=True)
def _pick_and_track(curve: FloatArray, gv: Float32Array, with_bands: bool, tracks: FloatArray,
                    dt: float, rate: FloatArray, lag_s: float, profiles: FloatArray,
                    par: FloatArray, out: FloatArray, joint: bool, tables: Any) -> None:
    """``pick_and_track``'s body, ``tables`` as one tuple: the same type from both of its
    callers (a ``*tables`` passed on would be typed apart from one passed from Python, and
    compiled twice). The flags are ``np.bool_`` values: a constant would compile each callee
    once more, for its literal type."""
    idx = clean_pick(curve, tables[0], tables[1], tables[2], tables[3], tables[4], tables[5],
                     tables[6], tables[7])
    taus, heights, bands = refine_peaks(idx, curve, tables[8], gv, tables[9], tables[10],
                                        tables[11], tables[12], tables[13], np.bool_(True),
                                        with_bands)
    _track(tracks, dt, rate, np.bool_(True), taus, heights, bands, np.zeros(0, dtype=np.intp),
           np.bool_(False), lag_s, np.bool_(True), profiles, par, out, joint,
           tables[N_PEAK_TABLES:])


@numba.njit(cache=True, nogil=True)
def average_and_track(spec: npt.NDArray[np.complex64], start: int,
                      avg: npt.NDArray[np.complex64], auto: Float32Array, lam: float,
                      first: bool, epsilon: float, gv: Float32Array, with_bands: bool,
                      tracks: FloatArray, dt: float, rate: FloatArray, lag_s: float,
                      profiles: FloatArray, par: FloatArray, out: FloatArray, joint: bool,
                      *tables: Any) -> None:
    """The whole hop after the FFT when the lag curve is the basis product: the front-end's
    averaging (``phat_average``, its arguments first), the curve (``lag_curve`` on the
    ``PeakTables``' half basis) and ``pick_and_track`` (its arguments after)."""
    phat_average(spec, start, avg, auto, lam, first, epsilon, gv)
    curve = lag_curve(tables[8], gv)
    _pick_and_track(curve, gv, with_bands, tracks, dt, rate, lag_s, profiles, par, out, joint,
                    tables)


@numba.njit(cache=True, nogil=True)
def identification_hop(tracks: FloatArray, index: int, dt: float, valid: bool,
                       taus: FloatArray, heights: FloatArray, lag_s: float, par: FloatArray,
                       out: FloatArray) -> None:
    """A hop while source ``index`` plays alone: its track follows the highest peak, with no
    motion input (the other tracks wait, confidence 0); the messages' values in ``out``."""
    conf = 0.0
    row = tracks[index]
    if valid and taus.size:
        predict(row, dt, 0.0, np.bool_(False), par)  # not a literal: one compile
        conf = update(row, taus[0], heights[0], lag_s, 0.0, 1.0, par[INIT_STD], par)
    for i in range(tracks.shape[0]):
        message(tracks[i], conf if i == index else 0.0, par, out[i])


def warm_up(fused_by_fft: bool | None) -> None:
    """Compile (or load from the cache) the tracking side's compiled functions that a tracker
    calls — the front-end's (``dsp.compiled``, ``dsp.ring_check``) and the hop's — for the
    types it passes, on tiny inputs. ``fused_by_fft``: the tracker's fused hop, by
    ``pick_and_track`` after the FFT lag curve (True) or by ``average_and_track`` (False);
    None: no fused hop. Each entry point compiles its whole call tree again (seconds), so
    only the one the tracker uses is built."""
    compiled_warm_up()
    check_warm_up()
    par = parameters(TrackerConfig(), 6e-4, 1.25e-4)
    tracks, out, rate = np.zeros((2, N_COLUMNS)), np.zeros((2, N_MESSAGE)), np.zeros(2)
    taus, heights, bands = np.array([1e-4, -2e-4]), np.array([0.5, 0.2]), np.zeros((2, 3))
    table = np.linspace(-1.0, 1.0, 9)
    joint = JointTables(-1.0, 4.0, np.cos(table), -np.sin(table), -1.0, 1.0, 1e-5, 16000.0,
                        1.5, 2)
    peaks = PeakTables(np.zeros(9), 2, 0.05, 1, table, np.cos(table), 0.25, 0.3,
                       np.zeros((3, 4), dtype=np.float32), np.ones(2),
                       np.zeros(1, dtype=np.intp), np.ones(1), table[2:7].copy(), 1.0)
    start(tracks[0], 1e-4, 8e-6, par)
    rate_hint(tracks, rate)
    identification_hop(tracks, 0, 0.03, True, taus, heights, 0.07, par, out)
    track_hop(tracks, 0.03, rate, True, taus, heights, bands, np.zeros(0, dtype=np.intp),
              False, 0.07, True, np.zeros((0, 1)), par, out, True, *joint)
    gv = np.zeros(4, dtype=np.float32)
    if fused_by_fft:
        pick_and_track(np.array([0.0, 1.0, 0.2, 0.5, 0.0]), gv, True, tracks, 0.03, rate, 0.07,
                       np.zeros((0, 1)), par, out, True, *peaks, *joint)
    elif fused_by_fft is not None:
        spec = np.ones((2, 4), dtype=np.complex64)
        avg, auto = np.zeros(2, dtype=np.complex64), np.zeros(2, dtype=np.float32)
        average_and_track(spec, 1, avg, auto, 0.9, True, 1e-3, gv, True, tracks, 0.03, rate,
                          0.07, np.zeros((0, 1)), par, out, True, *peaks, *joint)

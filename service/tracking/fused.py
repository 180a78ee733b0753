"""The identified mode's tracking hop in two or three compiled calls and an FFT (``TdoaTracker``).

The hop used to be a dozen compiled kernels (the check of the newest samples, the windowing,
the averaging, the lag curve, CLEAN, the refinement, the two tracking steps, the joint
refinement), each behind a few Python calls that checked and unpacked arguments, built the
``GccResult`` and the rate hint: of ~110 us per hop at 16 kHz about 50 were arithmetic. Here:

1. ``ring_check.check_and_window``: the hop's newest samples judged and, when usable, the frame
   windowed into the FFT's input (called from ``TdoaTracker._check_segment``);
2. the FFT (``GccPhat.transform``);
3. ``rate_and_average``: the rate hint of the live tracks, the forgetting factor
   (``GccPhat.forgetting_for``) and the averaging (``compiled.phat_average``);
4. the lag curve (``GccPhat.curve``: the basis product, or the inverse FFT at 48 kHz);
5. ``pick_and_track``: CLEAN, the refinement, and the tracking step with its joint refinement
   (``step.CompiledStep``), the messages' values left in the step's ``out``.

With the basis product for the curve, steps 3-5 are one call (``average_and_track``): two
compiled calls and the FFT a hop; the FFT curve (48 kHz) is a pyFFTW call between 3 and 5.

Each kernel calls the very ones the separate path calls, in the same order on the same arrays,
and its own arithmetic is that of the Python it replaces (no fastmath, Python's ``min`` /
``max`` argument order), so every output is the same to the bit (checked on 18 712 hops of
recorded scenes against the separate path).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from service.dsp.compiled import (
    clean_pick,
    joint_refine,
    lag_curve,
    phat_average,
    refine_peaks,
)
from service.dsp.gcc_phat import GccPhat
from service.dsp.joint import JointTables
from service.dsp.peaks import PeakTables
from service.messages import SourceTdoa
from service.tracking.step import (
    BIAS,
    LOST,
    N_COLUMNS,
    P00,
    PICKED_HEIGHT,
    PICKED_TAU,
    REACH,
    STARTED,
    STATE,
    CompiledStep,
    StepTables,
    _first_unless_above,
    _first_unless_below,
    predict_and_associate,
    update_and_coast,
)

FloatArray = npt.NDArray[np.float64]
# ``pick_and_track`` splits its tables at these counts (literal there)
assert (len(PeakTables._fields), len(StepTables._fields)) == (14, 6)


@numba.njit(cache=True, nogil=True)
def _rate_hint(packed: FloatArray, rate: FloatArray) -> float:
    """``TdoaTracker._rate_hint`` on the packed tracks: the largest |u + b| [s/s] of a live
    track (started, not lost), u the given rate (0 when not known); NaN for None (no live
    track, or none known and the largest 0)."""
    any_known, found, fastest = False, False, 0.0
    for i in range(packed.shape[0]):
        known = math.isfinite(rate[i])
        any_known = any_known or known
        if packed[i, STARTED] != 0.0 and packed[i, STATE] != LOST:
            value = abs((rate[i] if known else 0.0) + packed[i, BIAS])
            if not found or value > fastest:  # Python's max: the first of equal ones
                fastest, found = value, True
    if not found or not (any_known or fastest > 0):
        return np.nan
    return fastest


@numba.njit(cache=True, nogil=True)
def rate_and_average(packed: FloatArray, rate: FloatArray, forgetting: float,
                     min_forgetting: float, hop_s: float, smear_budget_s: float,
                     spec: npt.NDArray[np.complex64], start: int,
                     avg: npt.NDArray[np.complex64], auto: npt.NDArray[np.float32], first: bool,
                     epsilon: float, gv: npt.NDArray[np.float32]) -> float:
    """Steps 3 of the hop (module docstring): the forgetting factor (returned) for the live
    tracks' fastest expected |tau_dot| (``GccPhat.forgetting_for`` of the rate hint), then
    ``phat_average`` of ``spec`` with it. packed (n, N_COLUMNS) the tracks, rate (n,) the
    given tau rates [s/s]; hop_s [s]; the rest as ``phat_average``'s."""
    hint = _rate_hint(packed, rate)
    lam = forgetting
    if math.isfinite(hint):
        lam = 1.0 - abs(hint) * hop_s / smear_budget_s
        lam = _first_unless_below(forgetting, _first_unless_above(min_forgetting, lam))
    phat_average(spec, start, avg, auto, lam, first, epsilon, gv)
    return lam


@numba.njit(cache=True, nogil=True)
def pick_and_track(curve: FloatArray, gv: npt.NDArray[np.float32], with_bands: bool,
                   packed: FloatArray, dt: float, rate: FloatArray, lag_s: float,
                   profiles: FloatArray, joint: bool, *tables: Any) -> None:
    """Step 5 of the hop: CLEAN on ``curve`` (``peaks.pick_clean``), the refinement of its
    peaks (``compiled.refine_peaks``), then ``CompiledStep``'s hop on them (a valid frame):
    the tracks ``packed`` predicted by ``dt`` [s] at ``rate``, associated, jointly refined
    (``joint``: ``GccPhat.deflate``, when two or more took a peak), updated or coasted; the
    messages' values in the step's ``out``.

    ``tables``: the fields of ``PeakTables``, ``StepTables`` and ``JointTables`` one after the
    other, each an argument of its own (numba types a tuple argument in Python: a namedtuple
    of arrays cost ~8 us per call, its fields ~1.5).
    """
    pk = PeakTables(*tables[:14])  # literal bounds: numba slices a tuple only by constants
    st = StepTables(*tables[14:20])
    jt = JointTables(*tables[20:])
    idx = clean_pick(curve, pk.grid_kernel, pk.max_peaks, pk.min_relative, pk.block_reach,
                     pk.kx, pk.kv, pk.step_s, pk.min_height)
    taus, heights, bands = refine_peaks(idx, curve, pk.half_basis, gv, pk.omega,
                                        pk.band_starts, pk.band_scale, pk.lags, pk.reach, True,
                                        with_bands)
    scratch = st.scratch
    count = predict_and_associate(packed, dt, rate, True, taus, heights, bands, lag_s, profiles,
                                  st.limits, st.use_best, st.par, st.picks, scratch)
    if joint and count >= 2:  # ``association.jointly_refined``
        refined, _ = joint_refine(scratch[PICKED_TAU, :count].copy(),
                                  scratch[PICKED_HEIGHT, :count].copy(), jt.x0, jt.per, jt.kv,
                                  jt.kd, jt.k2, jt.reach, jt.cap, jt.sample_rate,
                                  jt.min_gap_samples, jt.passes)
        scratch[PICKED_TAU, :count] = refined
    update_and_coast(packed, st.picks, heights, lag_s, True, st.par, scratch, st.out)


@numba.njit(cache=True, nogil=True)
def average_and_track(packed: FloatArray, rate: FloatArray, forgetting: float,
                      min_forgetting: float, hop_s: float, smear_budget_s: float,
                      spec: npt.NDArray[np.complex64], start: int,
                      avg: npt.NDArray[np.complex64], auto: npt.NDArray[np.float32],
                      first: bool, epsilon: float, gv: npt.NDArray[np.float32], age: float,
                      hop: int, frame_length: int, sample_rate: int, with_bands: bool,
                      dt: float, profiles: FloatArray, joint: bool, *tables: Any) -> float:
    """Steps 3-5 of the hop in one call when the lag curve is the basis product
    (``compiled.lag_curve`` on the ``PeakTables``' half basis): ``rate_and_average``, the
    age of the estimate after it, the curve and ``pick_and_track``. ``age`` [samples] is the
    front-end's before the hop (``GccPhat.age``); returns the forgetting factor, with which the
    caller ages the front-end (``GccPhat.age_by``). Three dispatches and the Python between
    them cost ~4 us a hop at 16 kHz; the arguments are those of the three kernels."""
    lam = rate_and_average(packed, rate, forgetting, min_forgetting, hop_s, smear_budget_s,
                           spec, start, avg, auto, first, epsilon, gv)
    if not first:  # ``GccPhat.age_by`` and ``lag_s``, operation for operation
        age = lam * (age + hop)
    lag_s = (age + frame_length / 2.0) / sample_rate
    curve = lag_curve(tables[8], gv)  # ``PeakTables.half_basis``
    pick_and_track(curve, gv, with_bands, packed, dt, rate, lag_s, profiles, joint, *tables)
    return lam


class FusedHop:
    """Steps 2-5 of the hop (module docstring) for one PHAT front-end with CLEAN and the
    compiled tracking step; ``joint``: refine the picked peaks jointly."""

    def __init__(self, gcc: GccPhat, step: CompiledStep, joint: bool) -> None:
        peaks, tables = gcc.peak_tables(), gcc.joint_tables()
        if peaks is None or tables is None:
            raise ValueError("the fused hop needs a PHAT front-end with CLEAN")
        cfg = gcc.config
        self._gcc, self._step, self._joint = gcc, step, joint
        self._tables = (*peaks, *step.tables, *tables)
        self._start = gcc.band_start
        self._forgetting = (float(cfg.forgetting), float(cfg.min_forgetting),
                            cfg.hop / gcc.sample_rate, float(cfg.smear_budget_s))
        self._epsilon = float(cfg.phat_epsilon)
        self._sizes = (cfg.hop, cfg.frame_length, gcc.sample_rate)
        self._basis = not gcc.curve_by_fft  # the curve inside the compiled call

    def run(self, dt: float, rate: FloatArray, profiles: FloatArray | None) -> list[SourceTdoa]:
        """One hop on the frame that ``check_and_window`` windowed into the FFT's input: ``dt``
        [s] since the last, the given tau rates ``rate`` (n,) [s/s] (NaN: not known),
        ``profiles`` the expected band profiles or None. Returns the tracks' messages."""
        gcc, step = self._gcc, self._step
        spec = gcc.transform()
        avg, auto, first = gcc.averages()
        packed, gv = step.packed(), gcc.weighted
        if self._basis:
            lam = average_and_track(packed, rate, *self._forgetting, spec, self._start, avg,
                                    auto, first, self._epsilon, gv, gcc.age, *self._sizes,
                                    profiles is not None, dt, step.signature_profiles(profiles),
                                    self._joint, *self._tables)
            gcc.age_by(lam, first)
            return step.messages()
        lam = rate_and_average(packed, rate, *self._forgetting, spec, self._start, avg, auto,
                               first, self._epsilon, gv)
        lag_s = gcc.age_by(lam, first)
        pick_and_track(gcc.curve(gv), gv, profiles is not None, packed, dt, rate, lag_s,
                       step.signature_profiles(profiles), self._joint, *self._tables)
        return step.messages()


def warm_up() -> None:
    """Compile (or load from the cache) the kernels for the types the tracker passes."""
    packed, rate = np.zeros((2, N_COLUMNS)), np.zeros(2)
    packed[:, REACH], packed[:, STARTED], packed[:, P00] = 1e-3, 1.0, 1e-10
    spec = np.ones((2, 4), dtype=np.complex64)
    avg, auto = np.zeros(2, dtype=np.complex64), np.zeros(2, dtype=np.float32)
    gv = np.zeros(4, dtype=np.float32)
    rate_and_average(packed, rate, 0.9, 0.5, 0.03, 1e-5, spec, 1, avg, auto, True, 1e-3, gv)
    table = np.linspace(-1.0, 1.0, 9)
    lags = np.linspace(-0.5, 0.5, 5)
    peaks = PeakTables(np.zeros(9), 2, 0.05, 1, table, np.cos(table), 0.25, 0.3,
                       np.zeros((3, 4), dtype=np.float32), np.ones(2),
                       np.zeros(1, dtype=np.intp), np.ones(1), lags, 1.0)
    limits = np.array([0.05, 0.1, 5e-6, 0.3, 4.0, 2e-5, 6e-5, 0.0, 6e-5, 1e-5, 0.08, 0.5])
    steps = StepTables(np.ones(14), limits, True, np.zeros(2, dtype=np.intp),
                       np.zeros((5, 2)), np.zeros((2, 6)))
    joint = JointTables(table[0], 4.0, np.cos(table), -np.sin(table), -1.0, 1.0, 1e-5,
                        16000.0, 1.5, 2)
    for profiles in (np.zeros((0, 1)), np.ones((2, 1))):
        pick_and_track(np.array([0.0, 1.0, 0.2, 0.5, 0.0]), gv, True, packed, 0.03, rate, 0.07,
                       profiles, True, *peaks, *steps, *joint)
        average_and_track(packed, rate, 0.9, 0.5, 0.03, 1e-5, spec, 1, avg, auto, True, 1e-3,
                          gv, 0.0, 512, 2048, 16000, True, 0.03, profiles, True, *peaks, *steps,
                          *joint)

"""First arrivals in matched-filter outputs, compiled with numba (one call per hop).

Input: for each code and microphone, the analytic impulse-response estimate ``h`` (complex,
one code period long, circular), as the front-end's inverse FFT leaves it. The direct path is
found as ultra-wideband receivers find their first path: the strongest arrival, then,
searching forward from ``search_back`` samples before it, the first local maximum whose power
is above both a noise-relative and a peak-relative threshold, here on both microphones at
once: the first such arrival on one microphone with one on the other within ``max_lag``
samples (the pair's largest delay plus a tolerance) and of nearly its level (a direct path
reaches both microphones at nearly one level), so that a floor fluctuation on one
microphone alone is no arrival. The noise floor is the median power over a window just before
the search, divided by ln 2 (the median of an exponential law is ln 2 times its mean). The
TDOA then comes from the two peaks' carrier phases: the kernel is
symmetric about its centroid frequency ``f_c`` (in cycles per sample), so near its peak the
analytic response's phase is 2 pi f_c (t - t0); the difference of the two phases gives the
delay modulo 1 / f_c, the envelopes' parabolic peaks pick the period.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex64]

NOT_HEARD = 0  # the strongest arrival is below the detection threshold
HEARD = 1  # both microphones' direct paths found and consistent
INCONSISTENT = 2  # heard, but the two microphones' first arrivals are not one path


@numba.njit(cache=True, nogil=True)
def average_power(h: ComplexArray, previous: FloatArray, shift: int, alpha: float,
                  out: FloatArray) -> None:
    """out = (1 - alpha) previous + alpha |h|^2, (2, n_codes, period), ``previous`` moved
    ``shift`` samples earlier: a window ``shift`` samples later sees a periodic signal's
    arrivals that much earlier in its circular response."""
    n = h.shape[2]
    for m in range(h.shape[0]):
        for k in range(h.shape[1]):
            for i in range(n):
                p = h[m, k, i].real ** 2 + h[m, k, i].imag ** 2
                out[m, k, i] = (1.0 - alpha) * previous[m, k, (i + shift) % n] + alpha * p


@numba.njit(cache=True, nogil=True)
def _power(h: ComplexArray, out: FloatArray) -> None:
    for i in range(h.size):
        out[i] = h[i].real * h[i].real + h[i].imag * h[i].imag


@numba.njit(cache=True, nogil=True)
def _noise_floor(e: FloatArray, end: int, length: int, scratch: FloatArray) -> float:
    """Mean power of the ``length`` samples before circular index ``end`` (median / ln 2)."""
    n = e.size
    for i in range(length):
        scratch[i] = e[(end - length + i) % n]
    return float(np.median(scratch[:length])) / math.log(2.0)


@numba.njit(cache=True, nogil=True)
def _parabola(e: FloatArray, j: int) -> float:
    """Sub-sample offset of the peak at j from the amplitudes at j - 1, j, j + 1."""
    n = e.size
    a, b, c = math.sqrt(e[(j - 1) % n]), math.sqrt(e[j]), math.sqrt(e[(j + 1) % n])
    denom = a - 2.0 * b + c
    if denom >= 0.0:
        return 0.0
    return min(max(0.5 * (a - c) / denom, -0.5), 0.5)


@numba.njit(cache=True, nogil=True)
def _wrap(x: float, period: float) -> float:
    """x in [-period / 2, period / 2)."""
    return x - period * math.floor(x / period + 0.5)


@numba.njit(cache=True, nogil=True)
def _is_peak(e: FloatArray, i: int, threshold: float) -> bool:
    n = e.size
    return e[i] >= threshold and e[i] >= e[(i - 1) % n] and e[i] >= e[(i + 1) % n]


@numba.njit(cache=True, nogil=True)
def _partner(e: FloatArray, centre: int, max_lag: int, threshold: float) -> int:
    """Highest local maximum of ``e`` within ``max_lag`` of ``centre`` at or above
    ``threshold``, or -1."""
    n = e.size
    best, top = -1, threshold
    for k in range(-max_lag, max_lag + 1):
        i = (centre + k) % n
        if _is_peak(e, i, top):
            best, top = i, e[i]
    return best


@numba.njit(cache=True, nogil=True)
def _balanced(snr1: float, snr2: float, balance: float) -> bool:
    """Whether two arrivals' SNRs are within a factor ``balance`` of each other: a direct path
    reaches microphones 0.2 m apart at nearly one level (1.6 dB at 1 m)."""
    return snr1 <= balance * snr2 and snr2 <= balance * snr1


@numba.njit(cache=True, nogil=True)
def _first_pair(e1: FloatArray, e2: FloatArray, search_back: int, noise_len: int,
                first_snr: float, relative: float, detect_snr: float, max_lag: int,
                balance: float, scratch: FloatArray) -> tuple[int, int, float, float]:
    """(j1, j2, noise1, noise2): the earliest coincident arrival, a local maximum above its
    microphone's threshold with one on the other microphone within ``max_lag``, searched from
    ``search_back`` before the earlier strongest arrival; j1 = -1 when a microphone's
    strongest arrival is below ``detect_snr`` times its floor (not heard), j2 = -1 when no
    arrival pairs up (inconsistent)."""
    n = e1.size
    s1, s2 = int(np.argmax(e1)), int(np.argmax(e2))
    start = s1 if _wrap(float(s2 - s1), float(n)) >= 0 else s2
    noise1 = _noise_floor(e1, start - search_back, noise_len, scratch)
    noise2 = _noise_floor(e2, start - search_back, noise_len, scratch)
    if not (noise1 > 0.0 and noise2 > 0.0) or e1[s1] < detect_snr * noise1 or \
            e2[s2] < detect_snr * noise2:
        return -1, -1, noise1, noise2
    th1 = max(first_snr * noise1, relative * e1[s1])
    th2 = max(first_snr * noise2, relative * e2[s2])
    for k in range(-search_back, search_back + max_lag + 1):
        i = (start + k) % n
        if _is_peak(e1, i, th1):
            j2 = _partner(e2, i, max_lag, th2)
            if j2 >= 0 and _balanced(e1[i] / noise1, e2[j2] / noise2, balance):
                return i, j2, noise1, noise2
        if _is_peak(e2, i, th2):
            j1 = _partner(e1, i, max_lag, th1)
            if j1 >= 0 and _balanced(e1[j1] / noise1, e2[i] / noise2, balance):
                return j1, i, noise1, noise2
    return 0, -1, noise1, noise2


@numba.njit(cache=True, nogil=True)
def _gate_peak(e: FloatArray, centre: float, gate: int) -> int:
    """Highest local maximum of ``e`` within ``gate`` samples of circular position
    ``centre``, or -1."""
    n = e.size
    best, top = -1, -1.0
    middle = math.floor(centre + 0.5)
    for k in range(-gate, gate + 1):
        i = (middle + k) % n
        if e[i] > top and _is_peak(e, i, 0.0):
            best, top = i, e[i]
    return best


@numba.njit(cache=True, nogil=True)
def _fine_tau(h1: ComplexArray, h2: ComplexArray, e1: FloatArray, e2: FloatArray, j1: int,
              j2: int, carrier: float) -> float:
    """t2 - t1 [samples] of arrivals j1, j2: the carrier phases' difference, its period
    picked by the envelopes' parabolic peaks."""
    n = e1.size
    coarse = _wrap(j2 + _parabola(e2, j2) - j1 - _parabola(e1, j1), float(n))
    a, b = h1[j1], h2[j2]
    dphi = math.atan2(b.imag * a.real - b.real * a.imag, b.real * a.real + b.imag * a.imag)
    fine = _wrap(float(j2 - j1), float(n)) - dphi * carrier / (2.0 * math.pi)
    return fine + carrier * math.floor((coarse - fine) / carrier + 0.5)


@numba.njit(cache=True, nogil=True)
def _gated_pair(e1: FloatArray, e2: FloatArray, lag1: float, lag2: float, gate: int,
                gate_snr: float, relative: float, search_back: int, noise_len: int,
                max_lag: int, scratch: FloatArray) -> tuple[int, int, float, float]:
    """(g1, g2, noise1, noise2): the strongest arrival within ``gate`` of each microphone's
    predicted lag, g1 = -1 unless both are ``gate_snr`` over their floors (measured as in
    ``_first_pair``, before the arrival), ``relative`` of their strongest arrivals, and
    within ``max_lag`` of each other."""
    g1, g2 = _gate_peak(e1, lag1, gate), _gate_peak(e2, lag2, gate)
    if g1 < 0 or g2 < 0 or abs(_wrap(float(g2 - g1), float(e1.size))) > max_lag or \
            e1[g1] < relative * e1.max() or e2[g2] < relative * e2.max():
        return -1, -1, 0.0, 0.0
    noise1 = _noise_floor(e1, g1 - search_back, noise_len, scratch)
    noise2 = _noise_floor(e2, g2 - search_back, noise_len, scratch)
    if not (noise1 > 0.0 and noise2 > 0.0 and e1[g1] >= gate_snr * noise1
            and e2[g2] >= gate_snr * noise2):
        return -1, -1, noise1, noise2
    return g1, g2, noise1, noise2


@numba.njit(cache=True, nogil=True)
def _confirmed(now1: FloatArray, now2: FloatArray, j1: int, j2: int, ratio: float,
               search_back: int, noise_len: int, scratch: FloatArray) -> bool:
    """Whether this hop's powers ``now1``, ``now2`` have arrivals j1, j2 ``ratio`` over their
    floors too (an average remembers a source that stopped)."""
    floor1 = _noise_floor(now1, j1 - search_back, noise_len, scratch)
    floor2 = _noise_floor(now2, j2 - search_back, noise_len, scratch)
    return floor1 > 0.0 and floor2 > 0.0 and now1[j1] >= ratio * floor1 and \
        now2[j2] >= ratio * floor2


@numba.njit(cache=True, nogil=True)
def pair_arrivals(h: ComplexArray, search_back: int, noise_len: int, first_snr: float,
                  relative: float, detect_snr: float, max_lag: int, balance: float,
                  f_c: float, power: FloatArray, predicted: FloatArray, gate: int, gate_snr: float,
                  lags: FloatArray, tau: FloatArray, snr: FloatArray,
                  status: npt.NDArray[np.int64]) -> None:
    """For each code k, the TDOA of its direct path between the two microphones.

    h : (2, n_codes, period) complex64 analytic impulse responses, microphone-major: their
        phases at the arrivals give the TDOA's fraction of a sample;
    power : (2, n_codes, period) float64, the power in which the arrivals are detected (|h|^2,
        or its average over hops, ``average_power``); an arrival found in an average must be
        first_snr over this hop's floor too.
    predicted : (2, n_codes) [samples] each code's direct path per microphone predicted
        from its track (``predict_lags``), NaN without one. Within ``gate`` samples of a
        prediction an arrival ``gate_snr`` over the floor and ``relative`` of the strongest
        on both microphones is the direct path when the search from the strongest arrival
        finds none or only a later one (the direct path faded under its threshold, a
        reflection did not); an earlier one found wins (the track had locked on a
        reflection).
    search_back, noise_len, max_lag, gate : [samples]; first_snr, relative, detect_snr,
        gate_snr : power ratios; balance : the largest ratio of the two microphones'
        first-path SNRs in one path [1]; f_c : the kernel's centroid frequency [cycles per
        sample].
    Outputs: lags (2, n_codes), the arrivals taken [samples, sub-sample], NaN if none;
    (n_codes,): tau [samples], t2 - t1 (positive when the source is nearer
    microphone 1); snr, the weaker microphone's first-path power over its noise floor [1];
    status, NOT_HEARD | HEARD | INCONSISTENT.
    """
    n_codes, n = h.shape[1], h.shape[2]
    scratch = np.empty(noise_len)
    now1, now2 = np.empty(n), np.empty(n)
    carrier = 1.0 / f_c  # [samples] per carrier cycle
    for k in range(n_codes):
        e1, e2 = power[0, k], power[1, k]
        j1, j2, noise1, noise2 = _first_pair(e1, e2, search_back, noise_len, first_snr,
                                             relative, detect_snr, max_lag, balance,
                                             scratch)
        tau[k], snr[k], status[k] = 0.0, 0.0, NOT_HEARD
        _power(h[0, k], now1)
        _power(h[1, k], now2)
        if j1 >= 0 and j2 >= 0:
            if not _confirmed(now1, now2, j1, j2, first_snr, search_back, noise_len, scratch):
                j1 = -1  # in the average only: this hop does not hear it (it stopped)
        elif j1 >= 0:
            status[k] = INCONSISTENT
        if not math.isnan(predicted[0, k]):
            g1, g2, gnoise1, gnoise2 = _gated_pair(e1, e2, predicted[0, k], predicted[1, k],
                                                   gate,
                                                   gate_snr, relative, search_back,
                                                   noise_len, max_lag, scratch)
            if g1 >= 0 and (j1 < 0 or j2 < 0 or _wrap(float(j1 - g1), float(n)) > gate) \
                    and _confirmed(now1, now2, g1, g2, gate_snr, search_back, noise_len,
                                   scratch):
                j1, j2, noise1, noise2 = g1, g2, gnoise1, gnoise2
        lags[0, k], lags[1, k] = np.nan, np.nan
        if j1 < 0 or j2 < 0:
            continue
        fine = _fine_tau(h[0, k], h[1, k], e1, e2, j1, j2, carrier)
        tau[k] = fine
        snr[k] = min(e1[j1] / noise1, e2[j2] / noise2)
        status[k] = HEARD if abs(fine) <= max_lag else INCONSISTENT
        if status[k] == HEARD:
            lags[0, k] = j1 + _parabola(e1, j1)
            lags[1, k] = j2 + _parabola(e2, j2)


@numba.njit(cache=True, nogil=True)
def predict_lags(found: FloatArray, drift: FloatArray, since: npt.NDArray[np.int64], hop: int,
                 hold: int, period: int, out: FloatArray) -> None:
    """out (2, n_codes) [samples]: where each code's direct path should be one hop after
    ``found`` (2, n_codes), last found ``since`` (n_codes,) hops before it, each hop moving
    it ``hop`` earlier in the window plus its ``drift`` (2, n_codes) [samples per hop],
    modulo ``period``; NaN without a track or when last found more than ``hold`` hops ago."""
    for k in range(found.shape[1]):
        m = since[k] + 1
        for mic in range(2):
            if math.isnan(found[mic, k]) or m > hold:
                out[mic, k] = np.nan
            else:
                out[mic, k] = (found[mic, k] - m * (hop - drift[mic, k])) % period


@numba.njit(cache=True, nogil=True)
def update_tracks(lags: FloatArray, predicted: FloatArray, found: FloatArray,
                  drift: FloatArray, since: npt.NDArray[np.int64], gain: float,
                  period: int) -> None:
    """Each code's track after a hop whose arrivals are ``lags`` (2, n_codes), NaN if none,
    against ``predicted`` (``predict_lags``): ``found`` and ``since`` move to them; ``drift``
    moves by ``gain`` of the prediction's error per hop (from 0 when there was no
    prediction)."""
    for k in range(found.shape[1]):
        m = since[k] + 1
        if math.isnan(lags[0, k]):
            since[k] = m
            continue
        for mic in range(2):
            if math.isnan(predicted[mic, k]):
                drift[mic, k] = 0.0
            else:
                miss = _wrap(lags[mic, k] - predicted[mic, k], float(period))
                drift[mic, k] += gain * miss / m
            found[mic, k] = lags[mic, k]
        since[k] = 0


@numba.njit(cache=True, nogil=True)
def strong_taps(h: ComplexArray, above: float, within: float, out: ComplexArray) -> None:
    """``out`` = ``h`` (2, n_codes, period) where a tap's power is over ``above`` times its
    response's mean power and ``within`` times its peak, 0 elsewhere: the arrivals whose cross
    talk is worth cancelling (the mean is the floor's upper bound: it counts the peaks)."""
    n = h.shape[2]
    for m in range(h.shape[0]):
        for k in range(h.shape[1]):
            total, peak = 0.0, 0.0
            for i in range(n):
                p = h[m, k, i].real ** 2 + h[m, k, i].imag ** 2
                total += p
                peak = max(peak, p)
            threshold = max(above * total / n, within * peak)
            for i in range(n):
                p = h[m, k, i].real ** 2 + h[m, k, i].imag ** 2
                out[m, k, i] = h[m, k, i] if p > threshold else 0.0


@numba.njit(cache=True, nogil=True)
def subtract_cross_talk(spectra: ComplexArray, taps: ComplexArray, cross: ComplexArray,
                        out: ComplexArray) -> None:
    """out[m, k] = spectra[m, k] - sum_j taps[m, j] cross[j, k], per band bin: (2, n_codes,
    n_band) matched-filter spectra, strong taps' spectra, (n_codes, n_codes, n_band) maps."""
    n_mics, n_codes, n_band = spectra.shape
    for m in range(n_mics):
        for k in range(n_codes):
            for b in range(n_band):
                acc = spectra[m, k, b]
                for j in range(n_codes):
                    acc -= taps[m, j, b] * cross[j, k, b]
                out[m, k, b] = acc


def warm_up() -> None:
    """Compile (or load from the cache) ``pair_arrivals`` for the front-end's types."""
    h = np.zeros((2, 1, 64), dtype=np.complex64)
    h[:, 0, 10] = 1.0
    power = np.zeros((2, 1, 64))
    average_power(h, power.copy(), 4, 0.5, power)
    lags = np.full((2, 1), np.nan)
    pair_arrivals(h, 8, 8, 2.0, 0.1, 3.0, 4, 4.0, 0.25, power, lags.copy(), 2, 2.0, lags,
                  np.zeros(1), np.zeros(1), np.zeros(1, dtype=np.int64))
    found, drift, since = lags.copy(), np.zeros((2, 1)), np.zeros(1, dtype=np.int64)
    predict_lags(found, drift, since, 4, 2, 64, lags)
    update_tracks(lags, lags.copy(), found, drift, since, 0.3, 64)
    strong_taps(h, 10.0, 0.01, np.empty_like(h))
    band = np.zeros((2, 1, 8), dtype=np.complex64)
    subtract_cross_talk(band, band, np.zeros((1, 1, 8), dtype=np.complex64), band.copy())

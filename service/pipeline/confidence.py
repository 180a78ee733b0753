"""Calibrated confidence: the reported confidence of a track is the probability that its tau is
right (within one sample of its source's direct path, right identity).

The tracker's own confidence (``SourceTdoa.confidence``) grows with its peak's height: a
track locked on a strong reflection, or on another source's peak, reports it just as high.
``ConfidenceCalibrator`` runs after the tracker (the pipeline, ``aural-servo bench rooms``)
and reports, per source and hop,

    min(c, sigmoid(w . x))

with c the tracker's confidence and x the evidence of the track's last ``window_hops`` hops:

- ``near``: how far its tau is from the nearest other track's, min(|tau_i - tau_j|, 200 us)
  / 200 us (two tracks on one peak: one of them is wrong);
- ``bias``: 1;
- ``logit_c`` and ``logit_min_c``: logit of c now and of its minimum over the window
  (c clipped to [1e-3, 1 - 1e-3]);
- ``age``: hops in a row the track has been TRACKING, capped at 100, / 100 (a track just
  re-acquired is more often on the wrong peak);
- ``mismatch`` and ``mismatch_mean``: its signature mismatch now and its mean over the
  window; unknown (no peak taken) 0.5 once the run has shown signatures, and, for sources
  without signatures (white noise), the mean mismatch of the tuning set's tracking hops,
  0.33: no evidence either way;
- ``nis_exceedances``: updates of the window whose NIS exceeds ``nis_gate``, capped at 5;
- ``prior``: 1 when the tracker was given a motion prior for the hop.

The weights w are a logistic regression of "right" on x over the source-hops of the rooms
bench's tuning set only (``aural-servo bench rooms --fit-confidence`` prints them; the
held-out set is never used to choose them). The minimum with c keeps every feature the
tracker was unsure of as unsure as before: the servo's ``supervisor.min_confidence`` and its
weights see no confidence raised.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from service.messages import SourceTdoa, TdoaTracks, TrackState

FloatArray = npt.NDArray[np.float64]

FEATURES = ("near", "bias", "logit_c", "logit_min_c", "age", "mismatch", "mismatch_mean",
            "nis_exceedances", "prior")
NEAR_S = 200e-6  # a track this close to another's tau [s] counts as on one peak with it
AGE_HOPS = 100
MAX_EXCEEDANCES = 5
UNKNOWN_MISMATCH = 0.5  # a track that took no peak, the sources having signatures
TYPICAL_MISMATCH = 0.33  # the mean over the tuning set's tracking hops: sources without any
C_CLIP = 1e-3
# fitted on the tuning set: aural-servo bench rooms --set tuning --fit-confidence
TUNED_WEIGHTS = (1.111, 0.278, 0.218, 0.037, 0.505, -1.018, -2.248, -0.420, 0.578)


class ConfidenceConfig(BaseModel):
    """The calibration of the reported confidence (``service.pipeline.confidence``)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    enabled: bool = Field(True, description="report the calibrated confidence (False: the "
                          "tracker's own)")
    window_hops: int = Field(10, ge=1, le=200, description="hops of each track's evidence "
                             "window [hops]")
    nis_gate: float = Field(6.63, gt=0, description="an update's NIS above this counts as "
                            "an exceedance [1]")
    weights: tuple[float, ...] = Field(
        TUNED_WEIGHTS, min_length=len(FEATURES), max_length=len(FEATURES),
        description="logistic weights of the features " + ", ".join(FEATURES) + " [1]")


def _logit(c: float) -> float:
    c = min(max(c, C_CLIP), 1.0 - C_CLIP)
    return math.log(c / (1.0 - c))


class ConfidenceCalibrator:
    """Per-track evidence over the hops of one run, for ``n`` sources."""

    def __init__(self, config: ConfidenceConfig, n: int) -> None:
        self.config = config
        w = config.window_hops
        self._weights = config.weights
        self._age = [0] * n
        self._confidence: list[deque[float]] = [deque(maxlen=w) for _ in range(n)]
        self._mismatch: list[deque[float]] = [deque(maxlen=w) for _ in range(n)]
        self._exceeds: list[deque[bool]] = [deque(maxlen=w) for _ in range(n)]
        self.evidence: list[list[float]] = []  # the last hop's features (the fit reads them)
        self._signatures = False  # a mismatch was seen: the sources have signatures

    def features(self, tracks: TdoaTracks, prior: bool) -> list[list[float]]:
        """The features (``FEATURES``) of each source at hop ``tracks`` (one row per source),
        the evidence windows moved on by the hop; ``prior``: the tracker had a motion prior."""
        gate = self.config.nis_gate
        taus = [s.tau_s for s in tracks.sources]
        self._signatures = self._signatures or any(s.mismatch >= 0 for s in tracks.sources)
        unknown = UNKNOWN_MISMATCH if self._signatures else TYPICAL_MISMATCH
        rows = []
        for i, s in enumerate(tracks.sources):
            self._age[i] = self._age[i] + 1 if s.state is TrackState.TRACKING else 0
            window = self._confidence[i]
            window.append(s.confidence)
            if s.mismatch >= 0:
                self._mismatch[i].append(s.mismatch)
            if s.nis >= 0:
                self._exceeds[i].append(s.nis > gate)
            near = min((abs(t - s.tau_s) for j, t in enumerate(taus) if j != i),
                       default=NEAR_S)
            seen = self._mismatch[i]
            rows.append([
                min(near, NEAR_S) / NEAR_S,
                1.0,
                _logit(s.confidence),
                _logit(min(window)),
                min(self._age[i], AGE_HOPS) / AGE_HOPS,
                s.mismatch if s.mismatch >= 0 else unknown,
                sum(seen) / len(seen) if seen else unknown,
                float(min(sum(self._exceeds[i]), MAX_EXCEEDANCES)),
                1.0 if prior else 0.0,
            ])
        return rows

    def calibrate(self, tracks: TdoaTracks, prior: bool) -> TdoaTracks:
        """``tracks`` with each source's confidence min(c, sigmoid(w . x)) (``features``)."""
        w = self._weights
        sources: list[SourceTdoa] = []
        self.evidence = self.features(tracks, prior)
        for s, x in zip(tracks.sources, self.evidence, strict=True):
            score = math.fsum(a * b for a, b in zip(w, x, strict=True))
            p = 1.0 / (1.0 + math.exp(-score)) if score > -700 else 0.0
            sources.append(s if s.confidence <= p else _with_confidence(s, p))
        return TdoaTracks(tracks.sample_index, tracks.time_s, tuple(sources))


def _with_confidence(s: SourceTdoa, confidence: float) -> SourceTdoa:
    return SourceTdoa(s.tau_s, s.std_s, confidence, s.state, s.nis, s.mismatch)


def fit_weights(x: npt.ArrayLike, right: npt.ArrayLike, ridge: float = 1e-3,
                iterations: int = 50) -> FloatArray:
    """Logistic-regression weights (k,) of the labels ``right`` (m,) on the features ``x``
    (m, k), by Newton's method with a small ridge (the calibration's fit)."""
    a = np.asarray(x, dtype=float)
    y = np.asarray(right, dtype=float)
    w = np.zeros(a.shape[1])
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-(a @ w)))
        gradient = a.T @ (p - y) + ridge * w
        hessian = (a * (p * (1.0 - p))[:, None]).T @ a + ridge * np.eye(w.size)
        w -= np.linalg.solve(hessian, gradient)
    return w

"""The tracking hop of band-coded sources: track i takes only peaks of its own band's GCC.

The identified mode's hop is compiled (``step``); this one stays in Python: each band has its
own front-end, so its cost is theirs, not this glue's. Units are those of ``tracks``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from service.dsp.gcc_phat import GccPhat, GccResult
from service.messages import TrackState
from service.tracking.association import Pick, associate_bands, jointly_refined
from service.tracking.compiled import measurement_var
from service.tracking.config import TrackerConfig
from service.tracking.tracks import Track, coast, crowding

FloatArray = npt.NDArray[np.float64]


def band_coded_picks(tracks: list[Track], results: list[GccResult], u: FloatArray,
                     cfg: TrackerConfig, joint: GccPhat | None) -> list[Pick | None]:
    """(z [s], height, lag [s]) each track takes, or None; refined jointly by ``joint`` (the
    front-end, when there is one band only and joint refinement is configured)."""
    picks = associate_bands(tracks, results, u, cfg)
    return jointly_refined(picks, joint) if joint is not None else picks


def band_coded_hop(tracks: list[Track], results: list[GccResult], dt: float, ul: list[float],
                   kl: list[bool], cfg: TrackerConfig, joint: GccPhat | None) -> list[float]:
    """Predict every track by ``dt`` [s] at rates ``ul`` [s/s] (``kl``: given), give each its
    band's peak, update or coast (no merged tracks: the bands share no peak); returns each
    track's confidence for the hop."""
    predict_all(tracks, dt, ul, kl, cfg)
    valid = all(r.valid for r in results)
    u = np.array(ul, dtype=float)
    picks = band_coded_picks(tracks, results, u, cfg, joint) if valid else [None] * len(tracks)
    crowd = crowding(tracks, cfg.interference_separation_s, cfg.interference_inflation)
    return update_or_coast(tracks, picks, crowd, None, valid, ul, cfg)


def predict_all(tracks: list[Track], dt: float, ul: list[float], kl: list[bool],
                cfg: TrackerConfig) -> None:
    """Propagate every track by ``dt`` [s] at rates ``ul`` [s/s] (``kl``: given)."""
    for i, t in enumerate(tracks):
        noise = cfg.rate_noise_aided if kl[i] else cfg.rate_noise_free
        if kl[i] and ul[i] == 0.0 and t.state is not TrackState.TRACKING:
            t.hold_still()  # commanded still, no measurement: static sources do not move
        t.predict(dt, ul[i], noise, cfg.tau_noise)


def update_or_coast(tracks: list[Track], picks: list[Pick | None], crowd: list[float],
                    merged: list[bool] | None, valid: bool, ul: list[float],
                    cfg: TrackerConfig) -> list[float]:
    """Update each track with its pick (crowding ``crowd`` inflates its variance), or coast
    it (``merged``: it is heard inside another track's peak); each track's confidence."""
    confs = []
    for i, t in enumerate(tracks):
        pick = picks[i]
        if pick is None:
            confs.append(coast(t, cfg, merged is not None and merged[i], valid))
            continue
        z, h, lag = pick
        if not t.started:
            t.start(z, cfg.init_std_s * 4, cfg.init_rate_std)
        r = measurement_var(h, cfg.measurement_std_s, cfg.full_confidence_height) * crowd[i]
        t.update(z, lag, ul[i], r, cfg.max_rate)
        t.state = TrackState.TRACKING
        t.confidence = min(1.0, max(0.0, h / cfg.full_confidence_height))
        confs.append(t.confidence)
    return confs

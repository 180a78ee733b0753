"""``aural-servo bench rooms``: the TDOA tracker on rooms it was not built or tuned in.

The scenes (``room_scenes``) are robot-height layouts rendered by rir-generator (shoeboxes)
and by pyroomacoustics' hybrid image-source + ray-tracing renderer (furnished rooms), with the
array static, then driving and turning, then static again, and one source muted for 1-2 s.
The tracker runs as ``aural-servo tdoa`` runs it (identification slot by slot, then tracking)
twice on every recording: with the motion prior (the true tau rate each hop, as the daemon's
J_tau u) and without. Plain GCC-PHAT (the n largest peaks of one frame, oracle identity) runs
beside it on the same hops.

A source is right at a hop when its tau is within one sample (62.5 us) of the direct-path
truth and its track is not lost; a hop is right when every audible source is (a source is
inaudible while its mute overlaps the hop's window). Hops whose window reaches into the
identification, and the first window after it, are not scored.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
from pathlib import Path

import numpy as np
import numpy.typing as npt

from service.bench.bench_tdoa import oracle_errors, plain_front_end
from service.bench.room_scenes import (
    N_SOURCES,
    RT60_MS,
    SETS,
    Scene,
    cached_recording,
    corpus,
    default_cache_dir,
    open_cache,
)
from service.bench.tdoa_scenes import FS, TOLERANCE_S, C, D
from service.cli.cmd_tdoa import load_config
from service.cli.common import check_output_file, positive_int
from service.config import gcc_at_rate
from service.geometry import MicPair
from service.lab import lab_refusal
from service.messages import AudioBlock, TrackState
from service.pipeline.build import build_tdoa_tracker
from service.pipeline.confidence import (
    FEATURES,
    ConfidenceCalibrator,
    ConfidenceConfig,
    fit_weights,
)
from service.tracking import IdentificationError, TdoaConfig

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
SEGMENTS = ("static", "moving", "after")  # after identification / while moving / after motion
BINS = np.linspace(0.0, 1.0, 11)  # reported-confidence bins, the last one closed
RECOVERY_S = 1.0
BOTH_ROOMS = "both rooms"  # the rows pooling a set's rooms
QUICK = {"layouts": 1, "rt60s": (0, 150), "t_id": 1.5, "static_s": (1.5, 2.0), "moving_s": 3.0}
FULL = {"layouts": 5, "rt60s": RT60_MS, "t_id": 2.0, "static_s": (2.0, 3.0), "moving_s": 4.0}


@dataclasses.dataclass(frozen=True)
class Hops:
    """One method on one scene, per scored hop: end time t (k,) [s], segment (k,) index into
    SEGMENTS, audible (k, n), right (k, n), confidence (k, n) (the calibrated one,
    ``pipeline.confidence``; plain GCC-PHAT: NaN) and the calibration's features (k, n, f)
    (NaN where there are none)."""

    t: FloatArray
    segment: npt.NDArray[np.int64]
    audible: BoolArray
    right: BoolArray
    confidence: FloatArray
    features: FloatArray

    def all_right(self) -> BoolArray:
        """(k,) every audible source right."""
        return np.all(self.right | ~self.audible, axis=1)


def _hop_context(scene: Scene, ends: list[int], frame: int, fs: int
                 ) -> tuple[FloatArray, npt.NDArray[np.int64], BoolArray]:
    """End times (k,) [s], segments (k,) and audible masks (k, n) of hops ending at ``ends``."""
    t = np.array(ends, dtype=float) / fs
    t0, t1 = scene.motion_s
    segment = np.where(t < t0, 0, np.where(t < t1, 1, 2))
    audible = np.ones((t.size, N_SOURCES), dtype=bool)
    who, start, length = scene.mute
    audible[:, who] = (t <= start) | (t - frame / fs >= start + length)
    return t, segment, audible


def scored(end: int, scene: Scene, frame: int, fs: int) -> bool:
    """A hop ending at sample ``end`` is past the identification and the first window."""
    return end - frame >= round(scene.mix_start_s * fs) + frame


def run_tracker(scene: Scene, x: FloatArray, cfg: TdoaConfig, prior: bool, fs: int,
                calibration: ConfidenceConfig) -> Hops:
    """Identification slot by slot, then tracking hop by hop (``tau_rate`` the true rate with
    ``prior``, else none), the confidence calibrated as the pipeline does; an identification
    that fails scores every hop wrong."""
    tracker = build_tdoa_tracker(cfg, N_SOURCES, MicPair(D, C), fs)
    calibrator = ConfidenceCalibrator(calibration, N_SOURCES)
    n_id, hop, frame = round(scene.t_id * fs), cfg.gcc.hop, cfg.gcc.frame_length
    identified = True
    for i in range(N_SOURCES):
        tracker.begin_identification(i)
        tracker.push(AudioBlock(x[i * n_id : (i + 1) * n_id], i * n_id, fs, 0.0))
        try:
            tracker.end_identification()
        except IdentificationError:
            identified = False
            break
    ends, taus, conf, lost, evidence = [], [], [], [], []
    mix0 = N_SOURCES * n_id
    for start in range(mix0, x.shape[0] - hop + 1, hop) if identified else ():
        rate = scene.tau_rate((start + hop) / fs) if prior else None
        for raw in tracker.push(AudioBlock(x[start : start + hop], start, fs, 0.0), rate):
            tracks = calibrator.calibrate(raw, prior)
            if scored(tracks.sample_index, scene, frame, fs):
                ends.append(tracks.sample_index)
                taus.append(tracks.taus())
                conf.append(tracks.confidences())
                lost.append([s.state is TrackState.LOST for s in tracks.sources])
                evidence.append(calibrator.evidence)
    if not identified:
        ends = [e for e in range(mix0 + hop, x.shape[0] + 1, hop) if scored(e, scene, frame, fs)]
        taus = [np.full(N_SOURCES, np.inf)] * len(ends)
        conf = [np.zeros(N_SOURCES)] * len(ends)
        lost = [[True] * N_SOURCES] * len(ends)
        evidence = [np.full((N_SOURCES, len(FEATURES)), np.nan)] * len(ends)
    t, segment, audible = _hop_context(scene, ends, frame, fs)
    truth = np.array([scene.truth(tk) for tk in t]).reshape(-1, N_SOURCES)
    right = (np.abs(np.array(taus).reshape(-1, N_SOURCES) - truth) <= TOLERANCE_S) & \
        ~np.array(lost, dtype=bool).reshape(-1, N_SOURCES)
    return Hops(t, segment, audible, right, np.array(conf).reshape(-1, N_SOURCES),
                np.array(evidence, dtype=float).reshape(-1, N_SOURCES, len(FEATURES)))


def run_plain(scene: Scene, x: FloatArray, cfg: TdoaConfig, fs: int) -> Hops:
    """Plain GCC-PHAT on the tracker's hops: the n largest local maxima of one frame, no
    CLEAN, no memory, matched to the audible sources' truths at the window centre."""
    frame, hop = cfg.gcc.frame_length, cfg.gcc.hop
    gcc = plain_front_end(fs, N_SOURCES, MicPair(D, C))
    mix0 = round(scene.mix_start_s * fs)
    ends = [e for e in range(mix0 + hop, x.shape[0] + 1, hop) if scored(e, scene, frame, fs)]
    t, segment, audible = _hop_context(scene, ends, frame, fs)
    right = np.zeros((len(ends), N_SOURCES), dtype=bool)
    for k, end in enumerate(ends):
        est = gcc.process(x[end - frame : end]).taus
        truth = scene.truth((end - frame / 2) / fs)
        heard = audible[k]
        right[k, heard] = np.abs(oracle_errors(np.asarray(est), truth[heard])) <= TOLERANCE_S
    return Hops(t, segment, audible, right, np.full(right.shape, np.nan),
                np.full((*right.shape, len(FEATURES)), np.nan))


def recoveries(scene: Scene, hops: Hops) -> list[float]:
    """Recovery times [s] (inf: never) after every loss of a source: its track turning wrong
    after being right (from that hop's end), and its unmuting (from the mute's end); to the
    end of the first right hop after it."""
    out: list[float] = []
    who, start, length = scene.mute
    for i in range(N_SOURCES):
        heard, right = hops.audible[:, i], hops.right[:, i]
        events: list[tuple[int, float]] = []
        if i == who:
            after = np.flatnonzero(heard & (hops.t > start + length))
            if after.size:
                events.append((int(after[0]), start + length))
        idx = np.flatnonzero(heard)
        for a, b in itertools.pairwise(idx):
            if right[a] and not right[b] and b == a + 1:
                events.append((int(b), float(hops.t[b])))
        for k, since in events:
            back = np.flatnonzero(right[k:] & heard[k:])
            out.append(float(hops.t[k + back[0]] - since) if back.size else float("inf"))
    return out


@dataclasses.dataclass
class Group:
    """Hops of one (RT60, room, prior) cell, pooled over its scenes."""

    tracker: list[Hops] = dataclasses.field(default_factory=list)
    plain: list[Hops] = dataclasses.field(default_factory=list)
    recovery_s: list[float] = dataclasses.field(default_factory=list)
    rt60_measured_s: list[float] = dataclasses.field(default_factory=list)


def _shares(hops: list[Hops]) -> dict[str, float]:
    ok = np.concatenate([h.all_right() for h in hops])
    seg = np.concatenate([h.segment for h in hops])
    out = {"all": float(100 * ok.mean()) if ok.size else float("nan")}
    for s, name in enumerate(SEGMENTS):
        part = ok[seg == s]
        out[name] = float(100 * part.mean()) if part.size else float("nan")
    return out


def reliability(hops: list[Hops]) -> list[dict[str, float]]:
    """Per reported-confidence bin: audible source-hops and the share of them right [%]."""
    conf = np.concatenate([h.confidence[h.audible] for h in hops])
    right = np.concatenate([h.right[h.audible] for h in hops])
    which = np.clip(np.digitize(conf, BINS) - 1, 0, BINS.size - 2)
    rows = []
    for b in range(BINS.size - 1):
        sel = which == b
        rows.append({"lo": float(BINS[b]), "hi": float(BINS[b + 1]),
                     "count": int(np.count_nonzero(sel)),
                     "right_pct": float(100 * right[sel].mean()) if sel.any() else float("nan")})
    return rows


def summarise(key: tuple[int, str, bool], g: Group) -> dict:
    rec = np.array(g.recovery_s)
    return {
        "rt60_ms": key[0], "room": key[1], "prior": key[2],
        "rt60_measured_ms": float(np.nanmean(g.rt60_measured_s) * 1e3)
        if np.isfinite(g.rt60_measured_s).any() else float("nan"),
        "scenes": len(g.tracker),
        "hops": int(sum(h.t.size for h in g.tracker)),
        "source_hops": int(sum(np.count_nonzero(h.audible) for h in g.tracker)),
        "tracker_pct": _shares(g.tracker),
        "plain_pct": _shares(g.plain),
        "losses": int(rec.size),
        "back_within_1s_pct": float(100 * np.mean(rec <= RECOVERY_S)) if rec.size
        else float("nan"),
        "median_recovery_s": float(np.median(rec)) if rec.size else float("nan"),
        "never_back": int(np.count_nonzero(~np.isfinite(rec))),
    }


def _pct(v: float) -> str:
    return f"{v:6.1f}" if np.isfinite(v) else f"{'-':>6}"


def print_table(set_name: str, rows: list[dict], tables: dict[bool, list[dict]]) -> None:
    print(f"\nset {set_name}: share of hops with all audible sources right [%] "
          "(tracker | plain GCC-PHAT); losses and recovery of the tracker")
    print(f"{'RT60':>5}{'meas':>5} {'room':<26}{'prior':>6}{'hops':>6} |{'all':>6}{'static':>7}"
          f"{'moving':>7}{'after':>6} |{'all':>6}{'static':>7}{'moving':>7}{'after':>6} |"
          f"{'losses':>7}{'<=1s %':>7}{'median':>7}{'never':>6}")
    for r in rows:
        tr, pl = r["tracker_pct"], r["plain_pct"]
        meas = f"{r['rt60_measured_ms']:5.0f}" if np.isfinite(r["rt60_measured_ms"]) else "    -"
        med = f"{r['median_recovery_s']:7.2f}" if np.isfinite(r["median_recovery_s"]) else \
            f"{'-':>7}"
        print(f"{r['rt60_ms']:>5}{meas} {r['room']:<26}{'yes' if r['prior'] else 'no':>6}"
              f"{r['hops']:>6} |{_pct(tr['all'])}{_pct(tr['static']):>7}{_pct(tr['moving']):>7}"
              f"{_pct(tr['after'])} |{_pct(pl['all'])}{_pct(pl['static']):>7}"
              f"{_pct(pl['moving']):>7}{_pct(pl['after'])} |{r['losses']:>7}"
              f"{_pct(r['back_within_1s_pct']):>7}{med}{r['never_back']:>6}")
    for prior, table in tables.items():
        print(f"\nset {set_name}, reliability, motion prior {'yes' if prior else 'no'}: "
              "reported confidence -> measured share right (audible source-hops)")
        print("  " + "".join(f"{t['lo']:.1f}-{t['hi']:.1f}".rjust(9) for t in table))
        print("  " + "".join(f"{t['count']:>9}" for t in table) + "   source-hops")
        print("  " + "".join(f"{_pct(t['right_pct']):>9}" for t in table) + "   % right")


def fitted_weights(hops: list[Hops]) -> FloatArray:
    """The calibration's weights (``confidence.fit_weights``) fitted on the audible
    source-hops of ``hops`` that have features."""
    x = np.concatenate([h.features[h.audible] for h in hops])
    right = np.concatenate([h.right[h.audible] for h in hops])
    keep = np.all(np.isfinite(x), axis=1)
    return fit_weights(x[keep], right[keep])


def run_set(set_name: str, plan: dict, cfg: TdoaConfig, cache: Path, fs: int,
            fit: bool = False) -> dict:
    """Every scene of the set: tracker with and without the prior, plain GCC-PHAT; with
    ``fit``, the confidence weights fitted on the set, printed."""
    groups: dict[tuple[int, str, bool], Group] = {}
    pooled: dict[bool, list[Hops]] = {True: [], False: []}
    for scene in corpus(set_name, plan["layouts"], plan["rt60s"], plan["t_id"],
                        plan["static_s"], plan["moving_s"]):
        x, rt60 = cached_recording(scene, cache, fs)
        plain = run_plain(scene, x, cfg, fs)
        for prior in (True, False):
            hops = run_tracker(scene, x, cfg, prior, fs, ConfidenceConfig())
            lost = recoveries(scene, hops)
            for room in (scene.room.name, BOTH_ROOMS):
                g = groups.setdefault((scene.rt60_ms, room, prior), Group())
                g.tracker.append(hops)
                g.plain.append(plain)
                g.recovery_s.extend(lost)
                g.rt60_measured_s.append(rt60)
            pooled[prior].append(hops)
    order = sorted(groups, key=lambda k: (k[1] == BOTH_ROOMS, k[0]))  # the pooled rows last
    rows = [summarise(k, groups[k]) for k in order]
    tables = {prior: reliability(h) for prior, h in pooled.items()}
    print_table(set_name, rows, tables)
    out = {"set": set_name, "rows": rows,
           "reliability": {("prior" if p else "no_prior"): t for p, t in tables.items()}}
    if fit:
        weights = fitted_weights(pooled[True] + pooled[False])
        out["confidence_weights"] = weights.tolist()
        print(f"\nset {set_name}, confidence weights (supervisor.confidence.weights; "
              f"features {', '.join(FEATURES)}):\n  ({', '.join(f'{w:.3f}' for w in weights)})")
    return out


def main(args: argparse.Namespace) -> int:
    if (refusal := lab_refusal("bench rooms")) is not None:
        print(refusal, file=sys.stderr)
        return 1
    if args.json:  # written after the whole bench: a typo must not cost the bench
        check_output_file(Path(args.json), "--json")
    config = load_config(Path(args.config) if args.config else None)
    cfg = config.model_copy(update={"gcc": gcc_at_rate(config.gcc, FS)})
    plan = dict(QUICK if args.quick else FULL)
    if args.layouts:
        plan["layouts"] = args.layouts
    cache = open_cache(Path(args.cache) if args.cache else default_cache_dir())
    sets = list(SETS) if args.set == "both" else [args.set]
    print(f"rooms bench: d = {D} m, fs = {FS} Hz, frame {cfg.gcc.frame_length} / hop "
          f"{cfg.gcc.hop}, 20 dB SNR, {plan['layouts']} layout(s) per room and RT60, "
          f"identification {plan['t_id']} s per source, then static {plan['static_s'][0]} s, "
          f"moving {plan['moving_s']} s, static {plan['static_s'][1]} s; right tau: within "
          f"{TOLERANCE_S * 1e6:.1f} us; scene cache {cache}")
    out = [run_set(name, plan, cfg, cache, FS, args.fit_confidence) for name in sets]
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(out, fh, indent=1)
    return 0


def register(benches: argparse._SubParsersAction) -> None:
    parser = benches.add_parser("rooms", help="TDOA tracker on rooms of a second renderer "
                                "(tuning and held-out sets) vs plain GCC-PHAT")
    parser.add_argument("--set", choices=[*SETS, "both"], default="both",
                        help="which scenes (default: both, each reported on its own)")
    parser.add_argument("--quick", action="store_true",
                        help="RT60 0 and 150 ms, one layout per room, shorter scenes")
    parser.add_argument("--layouts", type=positive_int, default=0,
                        help="layouts per room and RT60 (default: 1 with --quick, else 5)")
    parser.add_argument("--config", default="", help="a service configuration (its [tdoa] "
                        "section) or a TOML file with [gcc] / [tracker] tables, as for tdoa")
    parser.add_argument("--cache", default="", help="scene cache directory (default: "
                        "$XDG_CACHE_HOME/aural-servo/rooms)")
    parser.add_argument("--json", default="", help="also write the figures to this file")
    parser.add_argument("--fit-confidence", action="store_true",
                        help="also fit the confidence calibration's weights on each set run "
                        "and print them (the defaults are those of --set tuning)")
    parser.set_defaults(handler=main)

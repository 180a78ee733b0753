"""``aural-servo bench tdoa``: the streaming TDOA tracker against plain GCC-PHAT and pra SRP-PHAT.

Rooms are pyroomacoustics shoeboxes 4.55 x 3.55 x 2.5 m, d = 0.2 m, white-noise sources at
20 dB SNR, RT60 ~ 0 / 75 / 150 / 300 ms (energy absorption 1.0 / 0.789 / 0.504 / 0.291 with
image orders 0 / 16 / 31 / 40). Each layout: every source alone in turn (identification), then
all together. Figures per method, measured side by side on the same hops: share of hops where
every source's tau is within one sample (62.5 us) of its direct-path truth with the right
identity (the baselines get an oracle identity: the best per-hop matching), inlier RMSE [us],
identity switches (tracker), and per-hop compute time median / p99 [ms].

The moving case rotates the array at 20 deg/s while it translates at 0.2 m/s (the scenes and
their recordings: ``tdoa_scenes``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from service.bench.tdoa_scenes import (
    FS,
    RT60,
    TOLERANCE_S,
    C,
    D,
    Layout,
    mic_xyz,
    moving_signal,
    random_layout,
    static_signal,
    true_taus,
)
from service.cli.common import check_output_file, positive_float, positive_int
from service.dsp.config import GccPhatConfig
from service.dsp.gcc_phat import GccPhat
from service.errors import ConfigError
from service.geometry import MicPair
from service.messages import AudioBlock
from service.pipeline.build import build_front_end, build_tdoa_tracker
from service.tracking.config import TdoaConfig

CASES = {"single", "static", "four", "moving"}


class SrpPhat:
    """pyroomacoustics SRP-PHAT on one frame, converted to tau: 181 cone angles, nfft 256.

    The pair is placed in its own frame (microphone 1 on +x), where a cone angle phi in [0, pi]
    gives tau = (d/c) cos(phi) whatever the array's pose in the room.
    """

    def __init__(self, n_src: int, fs: int = FS) -> None:
        import pyroomacoustics as pra  # ~1.5 s of imports: not at the start of every command

        mics = mic_xyz(np.zeros(3), 0.0)[:2]
        self.n_src = n_src
        self.nfft = round(256 * fs / FS)  # 16 ms snapshots at any rate
        self.top_hz = fs / 2 - 100.0
        grid = np.linspace(0.0, math.pi, 181)
        self.doa = pra.doa.algorithms["SRP"](mics, fs, self.nfft, c=C, num_src=n_src,
                                             azimuth=grid)
        self.win = np.hanning(self.nfft)

    def taus(self, frame: np.ndarray) -> np.ndarray:
        n = self.nfft
        blocks = frame[: frame.shape[0] // n * n].reshape(-1, n, 2) * self.win[None, :, None]
        spec = np.fft.rfft(blocks, axis=1).transpose(2, 1, 0)  # (mics, freq, snapshots)
        self.doa.locate_sources(spec, num_src=self.n_src, freq_range=[100.0, self.top_hz])
        return D / C * np.cos(np.asarray(self.doa.azimuth_recon))


@dataclasses.dataclass
class Record:
    """Per-hop errors (hops, n_src) [s] and compute times [s] of one method: wall clock and
    the thread's CPU time (the latter is what one core spends, whatever else runs)."""

    errors: list = dataclasses.field(default_factory=list)
    times: list = dataclasses.field(default_factory=list)
    cpu: list = dataclasses.field(default_factory=list)
    switches: int = 0


def oracle_errors(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Errors (n,) [s] after the best matching of estimates to truths (missing ones: inf): the
    identity no tracker can beat, for the baselines without one."""
    err = np.full(truth.size, np.inf)
    if est.size:
        cost = np.abs(est[:, None] - truth[None, :])
        rows, cols = linear_sum_assignment(cost)
        err[cols] = est[rows] - truth[cols]
    return err


def plain_front_end(fs: int, n_sources: int, mics: MicPair) -> GccPhat:
    """Plain GCC-PHAT, the baseline of the benches: the ``n_sources`` largest local maxima of
    one frame at ``fs`` [Hz], no CLEAN, no memory across frames."""
    cfg = GccPhatConfig.for_sample_rate(fs, forgetting=0.0, min_forgetting=0.0,
                                        max_peaks=n_sources, clean_sidelobes=False)
    return build_front_end(cfg, fs, mics)


def _switches(errors: np.ndarray, truths: np.ndarray, taus: np.ndarray) -> int:
    """Times a track starts sitting within one sample of another source than its own."""
    n = truths.shape[1]
    count = 0
    for i in range(n):
        other = np.abs(taus[:, i : i + 1] - np.delete(truths, i, axis=1)) <= TOLERANCE_S
        wrong = other.any(axis=1) & (np.abs(errors[:, i]) > TOLERANCE_S)
        count += int(np.count_nonzero(wrong[1:] & ~wrong[:-1]) + wrong[0])
    return count


def run_layout(x: np.ndarray, n_src: int, t_id: float, cfg: TdoaConfig, truth_at: Callable,
               rate_at: Callable | None, srp_every: int, recs: dict[str, Record],
               fs: int = FS) -> None:
    """Identification then the mix; each method in its own pass over the same hops (so no
    method's timing suffers from another's cache footprint); appends to ``recs``.

    rate_at : t [s] -> tau_rate (n_src,) [s/s] given to the tracker, or None (motion unknown).
    """
    tracker = build_tdoa_tracker(cfg, n_src, MicPair(D, C), fs)
    n_id, hop, frame_len = int(t_id * fs), cfg.gcc.hop, cfg.gcc.frame_length
    for i in range(n_src):
        tracker.begin_identification(i)
        tracker.push(AudioBlock(x[i * n_id : (i + 1) * n_id], i * n_id, fs, 0.0))
        tracker.end_identification()
    mix0 = n_src * n_id
    ends = list(range(mix0 + hop, x.shape[0] + 1, hop))
    scored = [e for e in ends if e - frame_len >= mix0 + frame_len]  # past the warm-up
    tr_err, tr_tau, truths = [], [], []
    for end in ends:
        rate = rate_at((end - mix0) / fs) if rate_at is not None else None
        c0, t0 = time.thread_time(), time.perf_counter()
        out = tracker.push(AudioBlock(x[end - hop : end], end - hop, fs, 0.0), rate)
        dt, dc = time.perf_counter() - t0, time.thread_time() - c0
        if end in scored:
            recs["tracker"].times.append(dt)
            recs["tracker"].cpu.append(dc)
            truths.append(truth_at((end - mix0) / fs))
            tr_tau.append(out[-1].taus())
            tr_err.append(tr_tau[-1] - truths[-1])
    recs["tracker"].errors.extend(tr_err)
    recs["tracker"].switches += _switches(np.array(tr_err), np.array(truths), np.array(tr_tau))
    # the baseline is plain GCC-PHAT: the n largest local maxima of one frame, no CLEAN
    plain = plain_front_end(fs, n_src, MicPair(D, C))
    _frames(plain.process, lambda r: r.taus, x, scored, frame_len, mix0, truth_at, 1,
            recs["plain"], fs)
    if srp_every > 0:
        srp = SrpPhat(n_src, fs)
        _frames(srp.taus, lambda r: r, x, scored, frame_len, mix0, truth_at, srp_every,
                recs["srp"], fs)


def _frames(method: Callable, taus_of: Callable, x: np.ndarray, ends: list[int], frame_len: int,
            mix0: int, truth_at: Callable, every: int, rec: Record, fs: int = FS) -> None:
    """A frame-by-frame baseline, scored against the truth at the window centre."""
    for k, end in enumerate(ends):
        if k % every:
            continue
        frame = x[end - frame_len : end]
        c0, t0 = time.thread_time(), time.perf_counter()
        est = taus_of(method(frame))
        rec.times.append(time.perf_counter() - t0)
        rec.cpu.append(time.thread_time() - c0)
        rec.errors.append(oracle_errors(est, truth_at((end - frame_len / 2 - mix0) / fs)))


def summarise(rec: Record) -> dict[str, float]:
    """All-sources-within-one-sample share [%], inlier RMSE [us], switches, time [ms]."""
    err = np.array(rec.errors) if rec.errors else np.zeros((0, 1))
    good = np.abs(err) <= TOLERANCE_S
    inl = err[good]
    times = np.array(rec.times) * 1e3 if rec.times else np.array([np.nan])
    cpu = np.array(rec.cpu) * 1e3 if rec.cpu else np.array([np.nan])
    return {
        "hops": int(err.shape[0]),
        "all_ok_pct": float(100 * good.all(axis=1).mean()) if err.size else float("nan"),
        "recall_pct": float(100 * good.mean()) if err.size else float("nan"),
        "inlier_rmse_us": float(np.sqrt(np.mean(inl**2)) * 1e6) if inl.size else float("nan"),
        "switches": rec.switches,
        "median_ms": float(np.median(times)),
        "p99_ms": float(np.percentile(times, 99)),
        "cpu_median_ms": float(np.median(cpu)),
        "cpu_p99_ms": float(np.percentile(cpu, 99)),
    }


def crlb_us(cfg: TdoaConfig, snr_db: float = 20.0, fs: int = FS) -> float:
    """Single-source CRLB std [us] for one frame (the Cramér-Rao bound of one GCC frame)."""
    rho = 10 ** (snr_db / 10)
    t = cfg.gcc.frame_length / fs
    f1, f2 = cfg.gcc.band_hz[0], min(cfg.gcc.band_hz[1], fs / 2)
    var = 3 * (1 + 2 * rho) / (8 * math.pi**2 * t * rho**2 * (f2**3 - f1**3))
    return math.sqrt(var) * 1e6


def run_case(name: str, rt60: int, n_src: int, n_layouts: int, moving: bool, aided: bool,
             args: argparse.Namespace, cfg: TdoaConfig) -> dict:
    rng = np.random.default_rng(args.seed + 1000 * rt60 + 10 * n_src + int(moving))
    fs = args.sample_rate
    recs = {k: Record() for k in ("tracker", "plain", "srp")}
    box = ((1.6, 2.95), (1.4, 2.15)) if moving else ((1.3, 3.25), (1.2, 2.35))
    for _ in range(n_layouts):
        lay = random_layout(rng, n_src, box)
        if moving:
            x, pose = moving_signal(lay, rt60, args.t_id, args.t_mix, rng, 0.2, math.radians(20),
                                    fs)

            def truth_at(t: float, pose: Callable = pose, lay: Layout = lay) -> np.ndarray:
                return true_taus(mic_xyz(*pose(t)), lay.sources)

            def rate_at(t: float, truth_at: Callable = truth_at) -> np.ndarray:
                return (truth_at(t + 1e-3) - truth_at(max(t - 1e-3, 0.0))) / 2e-3

            run_layout(x, n_src, args.t_id, cfg, truth_at, rate_at if aided else None,
                       args.srp_every, recs, fs)
        else:
            x = static_signal(lay, rt60, args.t_id, args.t_mix, rng, fs)
            truth = true_taus(mic_xyz(lay.centre, lay.theta), lay.sources)
            still = np.zeros(n_src)  # the robot is commanded to stay: tau_rate = J_tau 0 = 0
            run_layout(x, n_src, args.t_id, cfg, lambda t, tr=truth: tr, lambda t, z=still: z,
                       args.srp_every, recs, fs)
    return {"case": name, "rt60_ms": rt60, "n_src": n_src, "layouts": n_layouts,
            **{k: summarise(v) for k, v in recs.items()}}


def _print(row: dict) -> None:
    print(f"\n{row['case']}: RT60 {row['rt60_ms']} ms, {row['n_src']} sources, "
          f"{row['layouts']} layouts")
    print(f"  {'method':<10}{'hops':>6}{'all-ok %':>10}{'recall %':>10}{'RMSE us':>9}"
          f"{'switch':>8}{'med ms':>8}{'p99 ms':>8}{'cpu med':>9}{'cpu p99':>9}")
    for k in ("tracker", "plain", "srp"):
        m = row[k]
        if m["hops"] == 0:
            continue
        print(f"  {k:<10}{m['hops']:>6}{m['all_ok_pct']:>10.1f}{m['recall_pct']:>10.1f}"
              f"{m['inlier_rmse_us']:>9.2f}{m['switches'] if k == 'tracker' else '-':>8}"
              f"{m['median_ms']:>8.3f}{m['p99_ms']:>8.3f}{m['cpu_median_ms']:>9.3f}"
              f"{m['cpu_p99_ms']:>9.3f}")
    if row["srp"]["hops"]:
        ratio = row["srp"]["median_ms"] / row["tracker"]["median_ms"]
        cpu_ratio = row["srp"]["cpu_median_ms"] / row["tracker"]["cpu_median_ms"]
        print(f"  SRP-PHAT / tracker per-hop median time: {ratio:.1f}x wall, {cpu_ratio:.1f}x CPU")


def main(args: argparse.Namespace) -> int:
    if args.json:  # written after the whole bench: a typo must not cost the bench
        check_output_file(Path(args.json), "--json")
    fs = args.sample_rate
    if not 8000 <= fs <= 96000:
        raise ConfigError(f"--sample-rate must be 8000 ... 96000 Hz, got {fs}")
    cfg = TdoaConfig(gcc=GccPhatConfig.for_sample_rate(fs))  # 128 ms / 32 ms, band to Nyquist
    n = args.layouts if args.layouts else (6 if args.quick else 100)
    try:
        rts = [int(r) for r in args.rt60.split(",")] if args.rt60 else (
            [0, 150, 300] if args.quick else [0, 75, 150, 300])
    except ValueError as exc:
        raise ConfigError(f"--rt60 takes comma-separated integers [ms]: {exc}") from exc
    if not set(rts) <= set(RT60) or n < 1:
        raise ConfigError(f"--rt60 values must be among {sorted(RT60)}, --layouts >= 1")
    print(f"TDOA bench: d = {D} m, fs = {fs} Hz, frame {cfg.gcc.frame_length} / hop "
          f"{cfg.gcc.hop}, SNR 20 dB, identification {args.t_id} s per source, mix "
          f"{args.t_mix} s; single-source CRLB per frame {crlb_us(cfg, fs=fs):.3f} us; "
          f"right tau: within {TOLERANCE_S * 1e6:.1f} us")
    cases = set(args.cases.split(","))
    if not cases <= CASES:
        raise ConfigError(f"--cases must be among {sorted(CASES)}")
    n_extra = max(2, n // 5) if not args.layouts else n
    rows: list[dict] = []
    if "single" in cases:
        rows.append(run_case("1 source", 0, 1, n_extra, False, False, args, cfg))
        _print(rows[-1])
        if fs == FS:  # the research figure is for the 16 kHz frame
            print("  (3-source stochastic CRB for this frame: ~1.2-2.0 us, "
                  "a study before this repository)")
    for rt in rts if "static" in cases else []:
        rows.append(run_case("static", rt, 3, n, False, False, args, cfg))
        _print(rows[-1])
    for rt in ([150] if args.quick else [150, 300]) if "four" in cases else []:
        rows.append(run_case("4 sources", rt, 4, n_extra, False, False, args, cfg))
        _print(rows[-1])
    for aided in (True, False) if "moving" in cases else ():
        name = "moving, motion given" if aided else "moving, motion not given"
        rows.append(run_case(name, 150, 3, n_extra, True, aided, args, cfg))
        _print(rows[-1])
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(rows, fh, indent=1)
    return 0


def register(benches: argparse._SubParsersAction) -> None:
    parser = benches.add_parser("tdoa", help="TDOA tracker vs plain GCC-PHAT vs pra SRP-PHAT")
    parser.add_argument("--quick", action="store_true", help="6 layouts, fewer cases")
    parser.add_argument("--layouts", type=positive_int, default=0,
                        help="layouts per static case (default: 6 with --quick, else 100)")
    parser.add_argument("--rt60", default="", help="comma-separated RT60s [ms] from 0,75,150,300")
    parser.add_argument("--seed", type=int, default=2026, help="base random seed")
    parser.add_argument("--sample-rate", type=int, default=FS,
                        help="rendering and tracker rate [Hz] (default 16000; the GCC window "
                        "and hop keep 128 / 32 ms, the band goes to Nyquist)")
    parser.add_argument("--t-id", type=positive_float, default=1.0,
                        help="identification per source [s]")
    parser.add_argument("--t-mix", type=positive_float, default=2.0,
                        help="all sources together [s]")
    parser.add_argument("--srp-every", type=positive_int, default=1,
                        help="run SRP on every k-th hop")
    parser.add_argument("--cases", default="single,static,four,moving",
                        help="comma-separated subset of single,static,four,moving")
    parser.add_argument("--json", default="", help="also write the figures to this file")
    parser.set_defaults(handler=main)

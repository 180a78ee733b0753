"""Beacon front-end on rir-generator scenes (``service.beacons.scenes``).

``aural-servo bench beacons [--rt60 0 0.3 0.45] [--seeds 0-5] [--held-out] [--rooms
furnished]`` prints, per RT60,
the share of hops with every beacon right (TRACKING, within one sample of its direct-path TDOA
at the middle of the hop's window; the identity is the code's), the TDOA RMSE of the right
estimates [us], the share of right estimates among those reported with confidence >= 0.9, the
per-hop compute time median [ms] (one thread), and the same share and RMSE for unknown signals
in the same scenes (``unknown_score``). Tuning seeds are 0-99, held-out seeds 1000 and up
(other rooms, layouts, players and motions).

``--codes`` prints the code families' correlation figures instead (``code_figures``). Scenes:
``service.beacons.scenes`` (needs rir-generator, the ``lab`` extra); ``--rooms furnished``
draws each seed's scene in both furnished rooms of ``bench rooms``
(``service.bench.room_scenes``), rendered by pyroomacoustics' image sources and ray tracing.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass

import numpy as np
from pydantic import ValidationError

from service.beacons.codes import beacon_code
from service.beacons.config import BeaconsConfig, CodeFamily
from service.beacons.frontend import BeaconFrontEnd, receiver_weights
from service.beacons.scenes import (
    SPACING_M,
    BeaconRecording,
    BeaconScene,
    random_scene,
    render,
    room_scene,
)
from service.bench.bench_tdoa import oracle_errors, plain_front_end
from service.bench.room_renderers import Renderer
from service.bench.room_scenes import HELD_OUT_ROOMS, TUNING_ROOMS
from service.dsp.config import GccPhatConfig
from service.errors import ConfigError
from service.geometry import SPEED_OF_SOUND, MicPair
from service.lab import lab_refusal
from service.messages import AudioBlock, TrackState
from service.tracking.config import TdoaConfig

FS = 16000
HOP = 512
BLOCK = 1024
HELD_OUT_SEED = 1000


@dataclass(frozen=True)
class SceneScore:
    """One scene's hops: how many, how many with every beacon right, how many estimates
    (hops x beacons) were reported tracked but more than one sample off, the right
    estimates' errors [s], per-hop compute times [s], and (confidence, right) of every
    estimate."""

    hops: int
    all_right: int
    wrong: int
    errors: list[float]
    hop_s: list[float]
    calibration: list[tuple[float, bool]]
    beacons: int


def score(recording: BeaconRecording, config: BeaconsConfig) -> SceneScore:
    """Run the front-end over ``recording`` in blocks of ``BLOCK`` and score every hop."""
    n_beacons = len(recording.scene.beacons_m)
    tdoa = TdoaConfig(gcc=GccPhatConfig(hop=HOP))
    front = BeaconFrontEnd(config, tdoa, n_beacons, SPACING_M, recording.sample_rate)
    audio, fs = recording.audio, recording.sample_rate
    hops, all_right, wrong, errors, hop_s, calibration = 0, 0, 0, [], [], []
    for start in range(0, audio.shape[0] - BLOCK + 1, BLOCK):
        block = AudioBlock(audio[start:start + BLOCK], start, fs, 0.0)
        began = time.perf_counter()
        out = front.push(block)
        if out:
            hop_s.append((time.perf_counter() - began) / len(out))
        for tracks in out:
            middle = (tracks.sample_index + 1 - config.period_samples / 2) / fs
            truth = recording.tau_at(middle)[0]
            hops += 1
            right = []
            for source, true_tau in zip(tracks.sources, truth, strict=True):
                error = source.tau_s - true_tau
                tracked = source.state is TrackState.TRACKING
                ok = tracked and abs(error) <= 1 / fs
                wrong += tracked and not ok
                right.append(ok)
                calibration.append((source.confidence, ok))
                if ok:
                    errors.append(error)
            all_right += all(right)
    return SceneScore(hops, all_right, wrong, errors, hop_s, calibration, n_beacons)


def summary(scores: list[SceneScore]) -> dict[str, float]:
    """Figures over ``scores``: shares [%] of hops all right and of estimates right and wrong
    (tracked, more than one sample off), RMSE of the right ones [us], calibration, compute."""
    hops = sum(s.hops for s in scores)
    errors = np.concatenate([s.errors for s in scores]) if scores else np.zeros(0)
    pairs = [p for s in scores for p in s.calibration]
    estimates = sum(s.hops * s.beacons for s in scores)
    times = [t for s in scores for t in s.hop_s]
    confident = [ok for c, ok in pairs if c >= 0.9]
    return {
        "hops": hops,
        "all_right_pct": 100.0 * sum(s.all_right for s in scores) / max(hops, 1),
        "right_pct": 100.0 * errors.size / max(estimates, 1),
        "wrong_pct": 100.0 * sum(s.wrong for s in scores) / max(estimates, 1),
        "rmse_us": float(np.sqrt(np.mean(errors**2)) * 1e6) if errors.size else math.nan,
        "confident_right_pct": 100.0 * float(np.mean(confident)) if confident else math.nan,
        "confident_share_pct": 100.0 * len(confident) / max(len(pairs), 1),
        "hop_ms_median": float(np.median(times) * 1e3) if times else math.nan,
    }


def code_figures(family: CodeFamily, period: int, n_codes: int = 4) -> dict[str, float]:
    """Band-limited correlation figures of ``n_codes`` codes, as the front-end sees them
    (analytic matched-filter output with its Hann weight): the highest autocorrelation
    sidelobe beyond the main lobe (5 samples) and the highest cross-correlation, both relative
    to the autocorrelation peak [dB], and the codes' crest factor [dB]."""
    config = BeaconsConfig(family=family, period_samples=period)
    weights = receiver_weights(config, FS)
    spectra = [np.fft.rfft(beacon_code(k, config, FS)) for k in range(n_codes)]

    def envelope(a: int, b: int) -> np.ndarray:
        one_sided = np.zeros(period, dtype=complex)
        one_sided[: period // 2 + 1] = spectra[a] * np.conj(spectra[b]) * weights
        return np.abs(np.fft.ifft(one_sided))

    peak = envelope(0, 0).max()
    auto = max(np.max(np.r_[envelope(k, k)[5:-4]]) for k in range(n_codes)) / peak
    cross = max(envelope(a, b).max() for a in range(n_codes) for b in range(n_codes) if a != b)
    crest = max(np.max(np.abs(beacon_code(k, config, FS))) for k in range(n_codes))
    return {"autocorrelation_sidelobe_db": 20 * math.log10(auto),
            "cross_correlation_db": 20 * math.log10(cross / peak),
            "crest_factor_db": 20 * math.log10(crest)}


def unknown_score(recording: BeaconRecording, config: BeaconsConfig) -> SceneScore:
    """The paper's front-end on the same scene with unknown signals (``render(unknown=True)``):
    plain GCC-PHAT, the n largest peaks of each window, matched to the truths by an oracle
    (the best assignment, which no tracker can beat at identity), scored like ``score``."""
    n = len(recording.scene.beacons_m)
    gcc = plain_front_end(FS, n, MicPair(SPACING_M, SPEED_OF_SOUND))
    frame, audio = gcc.config.frame_length, recording.audio
    hops, all_right, wrong, errors = 0, 0, 0, []
    for end in range(frame, audio.shape[0] + 1, HOP):
        taus = np.asarray(gcc.process(audio[end - frame:end]).taus)
        truth = recording.tau_at((end - frame / 2) / FS)[0]
        err = oracle_errors(taus, truth)
        ok = np.abs(err) <= 1 / FS
        hops += 1
        all_right += bool(ok.all())
        wrong += int(np.count_nonzero(~ok))
        errors.extend(err[ok].tolist())
    return SceneScore(hops, all_right, wrong, errors, [], [], n)


def _scenes(rooms: str, seeds: list[int], rt60_s: float) -> list[BeaconScene]:
    """The scenes of ``seeds`` at ``rt60_s`` [s]: shoeboxes (``random_scene``), or each seed
    in each of the rooms bench's furnished rooms (``room_scene``)."""
    if rooms == "shoebox":
        return [random_scene(seed, rt60_s) for seed in seeds]
    furnished = [room for room in (*TUNING_ROOMS, *HELD_OUT_ROOMS)
                 if room.renderer is Renderer.PRA_HYBRID]
    return [room_scene(seed, rt60_s, room) for seed in seeds for room in furnished]


def _seeds(text: str) -> list[int]:
    first, _, last = text.partition("-")
    return list(range(int(first), int(last or first) + 1))


def register(benches: argparse._SubParsersAction) -> None:
    parser = benches.add_parser(
        "beacons", help="beacon front-end on rir-generator scenes vs unknown signals; codes")
    parser.add_argument("--rt60", type=float, nargs="+", default=[0.0, 0.3, 0.45],
                        help="reverberation times [s] (default 0 0.3 0.45)")
    parser.add_argument("--seeds", default="0-5", help="scene seeds, e.g. 0-5")
    parser.add_argument("--held-out", action="store_true",
                        help=f"the held-out seeds instead ({HELD_OUT_SEED} + the --seeds)")
    parser.add_argument("--rooms", choices=["shoebox", "furnished"], default="shoebox",
                        help="shoeboxes by rir-generator (default) or the rooms bench's two "
                        "furnished rooms by its pyroomacoustics hybrid renderer, each seed in "
                        "both")
    parser.add_argument("--family", default=CodeFamily.ZADOFF_CHU.value,
                        choices=[f.value for f in CodeFamily])
    parser.add_argument("--period", type=int, default=2048, help="code period [samples]")
    parser.add_argument("--codes", action="store_true",
                        help="print the code families' correlation figures instead")
    parser.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    """Print one JSON line per code family (``--codes``) or per RT60."""
    if args.codes:
        for family, period in ((CodeFamily.ZADOFF_CHU, 2048), (CodeFamily.GOLD, 2047),
                               (CodeFamily.KASAMI, 1023), (CodeFamily.KASAMI, 4095)):
            print(json.dumps({"family": family.value, "period": period,
                              **{k: round(v, 1) for k, v in code_figures(family, period).items()}}))
        return 0
    if (refusal := lab_refusal("bench beacons")) is not None:
        print(refusal, file=sys.stderr)
        return 1
    try:
        config = BeaconsConfig(family=CodeFamily(args.family), period_samples=args.period)
    except ValidationError as exc:
        raise ConfigError(f"--family/--period: {exc.errors()[0]['msg']}") from None
    offset = HELD_OUT_SEED if args.held_out else 0
    for rt60 in args.rt60:
        scenes = _scenes(args.rooms, [offset + seed for seed in _seeds(args.seeds)], rt60)
        beacon = summary([score(render(scene, config, FS), config) for scene in scenes])
        unknown = summary([unknown_score(render(scene, config, FS, unknown=True), config)
                           for scene in scenes])
        print(json.dumps({"rt60_s": rt60, "rooms": args.rooms, "held_out": args.held_out,
                          "family": args.family,
                          **{k: round(v, 3) for k, v in beacon.items()},
                          "unknown_all_right_pct": round(unknown["all_right_pct"], 3),
                          "unknown_right_pct": round(unknown["right_pct"], 3),
                          "unknown_rmse_us": round(unknown["rmse_us"], 3)}), flush=True)
    return 0

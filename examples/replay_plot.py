"""Replay a stereo recording through the pipeline and plot each source's τ with its τ*.

    python examples/replay_plot.py recording.wav home.json --out tau.png

``home.json`` is what ``aural-servo teach`` wrote (τ*, the sources' identities, the sample
rate); the recording starts with the identification (each source alone, in order), as
``aural-servo record`` and ``teach`` make it. The pipeline runs as fast as it can, no bus.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from matplotlib.figure import Figure

from service.config import ServiceConfig
from service.home import load_home
from service.replay import replay, replay_config


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("recording", type=Path, help="stereo WAV/FLAC, channel 0 = microphone 1")
    parser.add_argument("home", type=Path, help="home file written by aural-servo teach")
    parser.add_argument("--out", type=Path, default=Path("tau.png"), help="plot to write")
    args = parser.parse_args()
    home = load_home(args.home)
    config = replay_config(ServiceConfig(), args.recording, home, identify_seconds=None)
    times: list[float] = []
    taus: list[list[float]] = []  # per hop, per source [µs]; nan while a track is lost
    for hop in replay(config, home):
        times.append(hop.tracks.time_s)
        taus.append([s.tau_s * 1e6 if s.state.value != "lost" else float("nan")
                     for s in hop.tracks.sources])
    if not times:
        raise SystemExit(f"{args.recording}: too short for one hop")
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.add_subplot()
    for i, tau_star in enumerate(home.tau_star_s):
        colour = f"C{i}"
        ax.plot(times, [row[i] for row in taus], color=colour, lw=1, label=f"S{i + 1} τ")
        ax.axhline(tau_star * 1e6, color=colour, ls="--", lw=1, label=f"S{i + 1} τ*")
    ax.set(xlabel="time [s]", ylabel="τ = t₂ − t₁ [µs]", title=args.recording.name)
    fig.legend(loc="outside lower center", ncol=2 * len(home.tau_star_s), fontsize="small")
    fig.savefig(args.out, dpi=100)
    last = taus[-1]
    print(f"{len(times)} hops over {times[-1]:.1f} s; last τ [µs]: "
          + ", ".join(f"S{i + 1} {v:+.1f} (τ* {t * 1e6:+.1f})"
                      for i, (v, t) in enumerate(zip(last, home.tau_star_s, strict=True))))
    print(f"plot: {args.out}")


if __name__ == "__main__":
    main()

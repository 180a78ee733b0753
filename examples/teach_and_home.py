"""Teach a home and drive a simulated base back to it, from Python, in lockstep (no bus).

    python examples/teach_and_home.py --max-time 20

The simulated room of the paper's Fig. 3 (4.55 x 3.55 m, three loudspeakers, wall absorption
0.9): the home is taught with the microphones held at it (each source alone, then all), then
the base starts 1.5 m away and the control law u = -λ Ĵτ⁺ (τ - τ*) homes it, one hop of audio
rendered at the base's current pose per step, faster than real time.
"""

from __future__ import annotations

import argparse

import numpy as np

from service.control.config import ControlConfig
from service.scene import DEFAULT_SCENE
from service.simulation.closed_loop import LoopSettings, run_closed_loop, teach_home
from service.sources import RoomConfig, SimSourceConfig
from service.tracking import TdoaConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-time", type=float, default=40.0, help="give up after [s]")
    args = parser.parse_args()
    room = SimSourceConfig(room=RoomConfig(absorption=0.9))
    tdoa = TdoaConfig()  # the GCC window and hop for the room's 16 kHz
    home, start = DEFAULT_SCENE.home.to_pose(), DEFAULT_SCENE.start.to_pose()
    taught = teach_home(room, tdoa, home, teach_s=2.0)
    print(f"taught the home: tau* = {np.round(taught.tau_star * 1e6, 1)} µs")
    run = run_closed_loop(room, tdoa, ControlConfig(), taught, start,
                          LoopSettings(max_time_s=args.max_time))
    for t, pose in list(zip(run.times, run.poses, strict=True))[:: max(1, len(run.times) // 8)]:
        print(f"t = {t:5.1f} s  mic frame at x {pose[0]:.2f} m, y {pose[1]:.2f} m, "
              f"θ {np.degrees(pose[2]):5.1f}°")
    print(f"{'home reached' if run.success else 'not home'}: final error "
          f"{run.final_position_error_m * 100:.1f} cm, {run.final_heading_error_deg:.2f}° "
          f"after {run.times[-1]:.1f} s")
    raise SystemExit(0 if run.success else 1)


if __name__ == "__main__":
    main()

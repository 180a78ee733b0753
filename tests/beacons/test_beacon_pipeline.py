"""Beacon mode through the service's builder: the simulated room loops the codes and teach
finds every source's direct-path TDOA with no identification phase; the demo's reverberant
room at its start pose."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from service.beacons.frontend import BeaconFrontEnd
from service.config import load_config
from service.demo import DemoSettings, demo_config
from service.geometry import FieldModel, MicPair, ideal_tau
from service.messages import TrackState
from service.pipeline.build import build_tracker, teach
from service.scene import DEFAULT_SCENE
from service.sources import make_source

HOME = DEFAULT_SCENE.home.to_pose()


def beacon_room(tmp_path: Path, reverb: str) -> Path:
    path = tmp_path / "beacons.toml"
    path.write_text(
        "[source]\n"
        'type = "sim"\n'
        "block_size = 512\n"
        f"start_pose = {{ x = {HOME.x}, y = {HOME.y}, theta_deg = {math.degrees(HOME.theta)} }}\n"
        f"[source.room]\n{reverb}\n"
        "[beacons]\nenabled = true\n"
    )
    return path


def test_teach_in_an_anechoic_beacon_room_finds_the_direct_paths(tmp_path: Path) -> None:
    config = load_config(beacon_room(tmp_path, "absorption = 1.0"))
    assert isinstance(build_tracker(config), BeaconFrontEnd)
    with make_source(config.source) as source:
        home = teach(config, source, 3.0)
    truth = ideal_tau(HOME, DEFAULT_SCENE.source_array(), MicPair(0.2), FieldModel.NEAR)
    # 2.5 ms of the renderer's fractional-delay latency is common to both microphones
    np.testing.assert_allclose(home.tau_star_s, truth, atol=5e-6)
    assert home.identity == {}  # the codes are the identities


def test_a_reverberant_beacon_room_is_taught_within_a_sample(tmp_path: Path) -> None:
    config = load_config(beacon_room(tmp_path, "rt60_s = 0.15"))
    with make_source(config.source) as source:
        home = teach(config, source, 4.0)
    truth = ideal_tau(HOME, DEFAULT_SCENE.source_array(), MicPair(0.2), FieldModel.NEAR)
    np.testing.assert_allclose(home.tau_star_s, truth, atol=1 / 16000)


def test_the_demo_rooms_beacons_are_on_their_direct_paths_at_its_start() -> None:
    """The demo's room at RT60 300 ms (``aural-servo demo --beacons --rt60 0.3``, its seed),
    the microphones still at its start pose, 2.6-3 m from the beacons: every beacon's track
    is on its direct path (within one sample) in 85 % of the hops from 1 s to 4 s. With the
    first path allowed 15 dB under the strongest arrival, beacon 2's track took a floor peak
    pair 46 samples before its direct path (the floor there, the other codes' reverberant
    cross talk, is ~10 dB over the one measured before the search) and stayed on such peaks
    in every hop, its tau hundreds of microseconds off."""
    config = demo_config(DemoSettings(beacons=True, rt60_s=0.3), 7447)
    room = config.source.model_copy(update={"realtime": False})
    front = BeaconFrontEnd.from_service_config(config)
    start = room.start_pose.to_pose()
    truth = ideal_tau(start, DEFAULT_SCENE.source_array(), MicPair(0.2), FieldModel.NEAR)
    right = []
    with make_source(room) as source:
        while (block := source.read()) is not None and block.start_time < 4.0:
            for tracks in front.push(block):
                if tracks.time_s >= 1.0:
                    right.append([s.state is TrackState.TRACKING and abs(s.tau_s - t) <= 1 / 16000
                                  for s, t in zip(tracks.sources, truth, strict=True)])
    assert len(right) > 80
    assert np.mean(right, axis=0).min() >= 0.85

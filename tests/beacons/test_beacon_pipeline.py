"""Beacon mode through the service's builder: the simulated room loops the codes and teach
finds every source's direct-path TDOA with no identification phase."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from service.beacons.frontend import BeaconFrontEnd
from service.config import load_config
from service.geometry import FieldModel, MicPair, ideal_tau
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

"""Beacon scenes in the rooms bench's furnished rooms (``scenes.room_scene``): placement only,
rendering is the benchmark's (seconds per scene)."""

from __future__ import annotations

import numpy as np
import pytest

from service.beacons.scenes import room_scene
from service.bench.room_renderers import Renderer, RoomShape
from service.bench.room_scenes import HELD_OUT_ROOMS, TUNING_ROOMS

FURNISHED = [room for room in (*TUNING_ROOMS, *HELD_OUT_ROOMS)
             if room.renderer is Renderer.PRA_HYBRID]


@pytest.mark.parametrize("room", FURNISHED, ids=lambda room: room.name)
def test_a_furnished_scene_keeps_everything_clear_and_in_sight(room: RoomShape) -> None:
    for seed in range(3):
        scene = room_scene(seed, 0.3, room)
        assert scene.room is room and scene.seed == seed and scene.rt60_s == 0.3
        m1, m2 = scene.mics_at(np.linspace(0.0, scene.duration_s, 17))
        beacons = np.array(scene.beacons_m)
        assert room.is_free(np.vstack([m1, m2]), 0.3) and room.is_free(beacons, 0.3)
        assert all(room.sight_line_clear(m, b) for m in (*m1, *m2) for b in beacons)
    assert room_scene(0, 0.3, room) == room_scene(0, 0.3, room)
    assert room_scene(0, 0.3, room) != room_scene(1, 0.3, room)

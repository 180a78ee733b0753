"""Fast RIRs against pyroomacoustics' own, and the block convolver against plain convolution."""

from __future__ import annotations

import numpy as np
import pytest

from service.messages import Pose2D
from service.scene import DEFAULT_SCENE
from service.sources import RenderMethod, RoomConfig, SimSourceConfig, make_source
from service.sources.fast_rir import (
    BlockConvolver,
    FastRirs,
    PyroomacousticsRirs,
    SurfaceAbsorption,
    image_sources,
)

SOURCES = np.array([(*p, 1.2) for p in DEFAULT_SCENE.sources])
MICS = np.array([[2.1, 0.75, 1.2], [1.9, 0.76, 1.2]])


@pytest.mark.parametrize(("absorption", "order"), [(0.789, 16), (0.504, 31)])
def test_fast_rirs_match_pyroomacoustics(absorption: float, order: int) -> None:
    args = (DEFAULT_SCENE.room_size, SOURCES, absorption, order, 16000, 343.0)
    fast, reference = FastRirs(*args), PyroomacousticsRirs(*args)
    h_fast, h_ref = fast.rirs(MICS), reference.rirs(MICS)
    n = min(h_fast.shape[2], h_ref.shape[2])
    assert np.all(np.abs(h_ref[:, :, n:]) < 1e-3 * np.abs(h_ref).max())  # pruned tail only
    error = np.linalg.norm(h_fast[:, :, :n] - h_ref[:, :, :n], axis=2)
    assert np.max(error / np.linalg.norm(h_ref, axis=2)) < 0.01
    every = sum(
        image_sources(DEFAULT_SCENE.room_size, s, absorption, order, 16000)[1].size for s in SOURCES
    )
    assert sum(fast.n_images) < 0.5 * every  # the pruning did drop images


def test_fast_rirs_match_pyroomacoustics_with_a_floor_and_ceiling_of_their_own() -> None:
    absorption = SurfaceAbsorption(walls=0.5, floor=0.3, ceiling=0.9)
    args = (DEFAULT_SCENE.room_size, SOURCES, absorption, 14, 16000, 343.0)
    h_fast, h_ref = FastRirs(*args).rirs(MICS), PyroomacousticsRirs(*args).rirs(MICS)
    n = min(h_fast.shape[2], h_ref.shape[2])
    error = np.linalg.norm(h_fast[:, :, :n] - h_ref[:, :, :n], axis=2)
    assert np.max(error / np.linalg.norm(h_ref, axis=2)) < 0.01
    uniform = PyroomacousticsRirs(*args[:2], 0.5, *args[3:]).rirs(MICS)
    assert np.linalg.norm(uniform - h_ref) > 0.05 * np.linalg.norm(h_ref)  # it is another room


def test_a_floor_and_ceiling_that_absorb_everything_leave_the_horizontal_images() -> None:
    """Known geometry: with no floor or ceiling reflection every image lies at the source's
    height, and the images of the walls keep the walls' damping."""
    source = SOURCES[0]
    absorption = SurfaceAbsorption(walls=0.6, floor=1.0, ceiling=1.0)
    images, damping = image_sources(DEFAULT_SCENE.room_size, source, absorption, 6, 16000)
    heard = damping > 0
    np.testing.assert_allclose(images[2, heard], source[2])
    walls_only, walls_damping = image_sources(DEFAULT_SCENE.room_size, source, 0.6, 6, 16000)
    flat = np.isclose(walls_only[2], source[2])
    assert heard.sum() == flat.sum()
    np.testing.assert_allclose(np.sort(damping[heard]), np.sort(walls_damping[flat]))


def test_block_convolver_crossfades_between_rirs() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((2, 1, 300)), rng.standard_normal((2, 1, 300))
    dry = rng.standard_normal((4, 1, 128))
    conv = BlockConvolver(a, 128)
    out = [conv.process(dry[0]), conv.process(dry[1], b), conv.process(dry[2])]
    x = dry[:3, 0].ravel()
    with_a = np.stack([np.convolve(x, a[m, 0])[:384] for m in range(2)], axis=1)
    with_b = np.stack([np.convolve(x, b[m, 0])[:384] for m in range(2)], axis=1)
    np.testing.assert_allclose(out[0], with_a[:128], atol=1e-12)
    fade = (0.5 - 0.5 * np.cos(np.pi * (np.arange(128) + 0.5) / 128))[:, None]
    np.testing.assert_allclose(
        out[1], (1 - fade) * with_a[128:256] + fade * with_b[128:256], atol=1e-12
    )
    np.testing.assert_allclose(out[2], with_b[256:], atol=1e-12)


def test_both_renderers_give_the_same_room() -> None:
    config = SimSourceConfig(
        room=RoomConfig(rt60_s=0.075), snr_db=None, identification_s=0.0, block_size=400
    )
    fast = make_source(config)
    naive = make_source(config.model_copy(update={"renderer": RenderMethod.PYROOMACOUSTICS}))
    for source in (fast, naive):
        source.set_mic_pose(Pose2D(2.2, 0.9, 0.1))
    y_fast = np.concatenate([fast.read().samples for _ in range(8)]).astype(float)
    y_naive = np.concatenate([naive.read().samples for _ in range(8)]).astype(float)
    assert fast.rir_updates == naive.rir_updates == 1
    assert np.linalg.norm(y_fast - y_naive) < 0.01 * np.linalg.norm(y_naive)

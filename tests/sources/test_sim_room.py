"""The simulated room: plain convolution when still, geometric TDOAs, smooth motion, schedule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from service.errors import ConfigError, GeometryError
from service.geometry import FieldModel, MicPair, ideal_tau
from service.messages import Pose2D
from service.scene import DEFAULT_SCENE, PoseConfig
from service.sources import RoomConfig, SimSourceConfig, SimSourceSpec, make_source
from service.sources.fast_rir import BlockConvolver, SurfaceAbsorption
from service.sources.schedule import Phase
from service.sources.signals import BandNoise, make_signal
from service.sources.sim_room import reflection_order, resolve_reverb

FS = 16000
ONE_SAMPLE = 1 / FS


def _render(source, frames: int) -> np.ndarray:
    blocks = []
    while sum(b.n_frames for b in blocks) < frames:
        blocks.append(source.read())
    return np.concatenate([b.samples for b in blocks])[:frames].astype(float)


def _gcc_phat_tau(x1: np.ndarray, x2: np.ndarray, max_tau: float, up: int = 16) -> float:
    """TDOA t2 - t1 [s] (positive when the sound reaches mic 1 first), PHAT, x16 interpolation."""
    n = 1 << (len(x1) * 2 - 1).bit_length()
    cross = np.conj(np.fft.rfft(x1, n)) * np.fft.rfft(x2, n)
    r = np.fft.irfft(cross / np.maximum(np.abs(cross), 1e-12), n * up)
    lags = np.arange(-math.ceil(max_tau * FS * up), math.ceil(max_tau * FS * up) + 1)
    return lags[np.argmax(r[lags])] / (FS * up)


def test_constant_pose_equals_plain_convolution_for_any_block_size() -> None:
    config = SimSourceConfig(
        room=RoomConfig(rt60_s=0.15), snr_db=None, identification_s=0.0, block_size=320
    )
    frames = 12000
    with make_source(config) as source:
        rendered = _render(source, frames)
        rirs = source.rirs
    dry = [
        make_signal(s.signal, FS, config.seed, i).generate(frames)
        for i, s in enumerate(config.sources)
    ]
    expected = np.stack(
        [sum(np.convolve(dry[s], rirs[m, s])[:frames] for s in range(3)) for m in range(2)], axis=1
    )
    error = np.max(np.abs(rendered - expected)) / np.max(np.abs(expected))
    print(f"constant pose vs plain convolution: max error {error:.1e} of the peak")
    assert error < 1e-6
    with make_source(config.model_copy(update={"block_size": 1000})) as other:
        np.testing.assert_allclose(_render(other, frames), rendered, atol=1e-6)


@pytest.mark.parametrize("pose", [DEFAULT_SCENE.start, DEFAULT_SCENE.home])
def test_direct_path_tdoa_equals_geometry_within_one_sample(pose: PoseConfig) -> None:
    config = SimSourceConfig(
        room=RoomConfig(rt60_s=0.15),
        snr_db=20.0,
        identification_s=0.5,
        start_pose=pose,
        block_size=400,
    )
    mics = MicPair(config.mic_spacing)
    truth = ideal_tau(pose.to_pose(), DEFAULT_SCENE.source_array(), mics, FieldModel.NEAR)
    with make_source(config) as source:
        signal = _render(source, round(1.5 * FS))
    for k in range(3):
        window = signal[round((0.5 * k + 0.05) * FS) : round(0.5 * (k + 1) * FS)]
        tau = _gcc_phat_tau(window[:, 0], window[:, 1], mics.max_tau + ONE_SAMPLE)
        print(f"source {k}: tau {tau * 1e6:.1f} us, geometry {truth[k] * 1e6:.1f} us")
        assert abs(tau - truth[k]) <= ONE_SAMPLE, f"source {k}: {tau} s vs {truth[k]} s"


def test_moving_pose_has_no_discontinuity_at_block_edges() -> None:
    block = 320
    low = SimSourceSpec(position=DEFAULT_SCENE.sources[0], signal=BandNoise(low_hz=80, high_hz=400))
    config = SimSourceConfig(
        room=RoomConfig(rt60_s=0.075),
        sources=(low,),
        snr_db=None,
        identification_s=0.0,
        block_size=block,
        rir_update_s=0.0,
    )
    start = config.start_pose.to_pose()
    with make_source(config) as source:
        out = []
        for k in range(60):  # 0.5 m/s and 1 rad/s: 1 cm and 1.1 degrees per block
            source.set_mic_pose(
                Pose2D(start.x + 0.01 * k, start.y + 0.005 * k, start.theta + 0.02 * k)
            )
            out.append(source.read().samples.astype(float))
        assert source.rir_updates == 59
    y = np.concatenate(out)[block * 5 :]
    step = np.abs(np.diff(y, axis=0))
    edges = np.arange(block - 1, len(step), block)
    interior = np.delete(step, edges, axis=0)
    print(
        f"largest step at block edges {np.max(step[edges]):.2e}, elsewhere {np.max(interior):.2e}"
    )
    assert np.max(step[edges]) <= np.max(interior)
    # The same edge with a hard RIR switch does jump: the test can see a click.
    rir_a, rir_b = (
        _rirs_at(config, start),
        _rirs_at(config, Pose2D(start.x + 0.3, start.y, start.theta + 0.6)),
    )
    dry = make_signal(low.signal, FS, 0).generate(block * 20).reshape(20, 1, block)
    conv_a, conv_b = BlockConvolver(rir_a, block), BlockConvolver(rir_b, block)
    ya = np.concatenate([conv_a.process(d) for d in dry])
    yb = np.concatenate([conv_b.process(d) for d in dry])
    spliced = np.concatenate((ya[: block * 10], yb[block * 10 :]))
    jump = np.abs(np.diff(spliced, axis=0))[block * 10 - 1]
    print(f"hard switch: step {np.max(jump):.2e} vs {np.max(np.abs(np.diff(ya, axis=0))):.2e}")
    assert np.max(jump) > np.max(np.abs(np.diff(ya, axis=0)))


def _rirs_at(config: SimSourceConfig, pose: Pose2D) -> np.ndarray:
    moved = config.model_copy(
        update={"start_pose": PoseConfig(x=pose.x, y=pose.y, theta_deg=math.degrees(pose.theta))}
    )
    with make_source(moved) as source:
        return source.rirs


def test_identification_schedule_and_phase() -> None:
    config = SimSourceConfig(
        identification_s=0.1,
        snr_db=None,
        block_size=800,
        fade_s=0.0,
        room=RoomConfig(absorption=1.0),
    )
    with make_source(config) as source:
        schedule = source.schedule
        assert schedule.identification_end_s == pytest.approx(0.3)
        seen = []
        while source.phase is Phase.IDENTIFICATION:
            seen.append((schedule.identifying(source.time_s), schedule.active(source.time_s)))
            source.read()
        assert source.time_s == pytest.approx(0.3)
        assert schedule.active(source.time_s) == (True, True, True)
    assert seen == [
        (0, (True, False, False)),
        (0, (True, False, False)),
        (1, (False, True, False)),
        (1, (False, True, False)),
        (2, (False, False, True)),
        (2, (False, False, True)),
    ]
    gains = schedule.gains(0, round(0.4 * FS), FS)
    assert np.array_equal(gains.sum(axis=0)[: round(0.3 * FS)], np.ones(round(0.3 * FS)))
    assert np.all(gains[:, round(0.3 * FS) :] == 1)


def test_off_interval_silences_one_source() -> None:
    spec = [
        SimSourceSpec(position=p, off_intervals=((0.1, 0.2),))
        if i == 1
        else SimSourceSpec(position=p)
        for i, p in enumerate(DEFAULT_SCENE.sources)
    ]
    config = SimSourceConfig(sources=tuple(spec), identification_s=0.0, fade_s=0.01)
    schedule = make_source(config).schedule
    assert schedule.active(0.15) == (True, False, True)
    assert schedule.active(0.25) == (True, True, True)
    g = schedule.gains(0, round(0.3 * FS), FS)[1]
    assert g[round(0.15 * FS)] == 0 and g[round(0.25 * FS)] == 1
    assert np.max(np.abs(np.diff(g))) < 0.01  # ramps, no step


def test_deterministic_for_a_seed() -> None:
    config = SimSourceConfig(block_size=320, identification_s=0.0)
    with make_source(config) as a, make_source(config) as b:
        np.testing.assert_array_equal(_render(a, 3200), _render(b, 3200))
    with make_source(config.model_copy(update={"seed": 1})) as c, make_source(config) as d:
        assert not np.allclose(_render(c, 3200), _render(d, 3200))


def test_reverberation_settings_map_to_absorption_and_order() -> None:
    assert resolve_reverb(RoomConfig(rt60_s=0.15)) == (0.504, 31)
    assert resolve_reverb(RoomConfig(rt60_s=0.075)) == (0.789, 16)
    assert resolve_reverb(RoomConfig()) == (1.0, 0)
    # the paper's gamma is the wall energy absorption coefficient
    assert resolve_reverb(RoomConfig(absorption=0.7)) == (0.7, 12)
    assert resolve_reverb(RoomConfig(absorption=0.9)) == (0.9, 6)
    assert resolve_reverb(RoomConfig(absorption=0.8, max_order=20)) == (0.8, 20)
    with pytest.raises(ConfigError, match="out of reach"):
        resolve_reverb(RoomConfig(size=(10.0, 10.0, 3.0), rt60_s=0.05))


def test_a_floor_and_ceiling_of_their_own_and_the_order_of_the_least_absorbing() -> None:
    furnished = RoomConfig(absorption=0.5, floor_absorption=0.3, ceiling_absorption=0.7)
    assert resolve_reverb(furnished) == (SurfaceAbsorption(0.5, 0.3, 0.7), reflection_order(0.3))
    carpet = RoomConfig(absorption=0.5, floor_absorption=0.6)
    assert resolve_reverb(carpet) == (SurfaceAbsorption(0.5, 0.6, 0.5), reflection_order(0.5))
    order_given = furnished.model_copy(update={"max_order": 9})
    assert resolve_reverb(order_given)[1] == 9
    for bad in ({"floor_absorption": 0.3}, {"rt60_s": 0.3, "ceiling_absorption": 0.7}):
        with pytest.raises(ValidationError, match="need the walls' absorption"):
            RoomConfig(**bad)


def test_pose_outside_the_room_is_refused() -> None:
    with make_source(SimSourceConfig()) as source:
        with pytest.raises(GeometryError, match="outside the room"):
            source.set_mic_pose(Pose2D(4.5, 1.0, 0.0))
        with pytest.raises(GeometryError, match="of a source"):
            source.set_mic_pose(Pose2D(4.232 - 0.1, 2.734, 0.0))


def test_ray_tracing_needs_the_pyroomacoustics_renderer() -> None:
    room = RoomConfig(absorption=0.7, max_order=3, ray_tracing=True)
    with pytest.raises(ValueError, match="ray_tracing needs renderer='pyroomacoustics'"):
        SimSourceConfig(room=room)
    config = SimSourceConfig(room=room, renderer="pyroomacoustics", identification_s=0.0)
    with make_source(config) as source:
        rirs = source.rirs
        block = source.read()
    late = rirs[:, :, round(0.05 * FS) :]  # beyond order-3 images: the ray-traced tail
    assert np.all(np.linalg.norm(late, axis=2) > 0.01 * np.linalg.norm(rirs, axis=2))
    assert block.samples.shape == (320, 2) and np.all(np.isfinite(block.samples))


def test_duration_ends_the_stream() -> None:
    config = SimSourceConfig(duration_s=0.05, block_size=320, identification_s=0.0)
    with make_source(config) as source:
        sizes = []
        while (block := source.read()) is not None:
            sizes.append(block.n_frames)
    assert sizes == [320, 320, 160]

"""The runner's warm-up: the last hop recomputed before the next block, changing nothing."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from service.config import IdentificationConfig, ServiceConfig
from service.pipeline.build import build_pipeline
from service.pipeline.runner import MAX_WARM_OVERRUNS, PipelineRunner
from service.pipeline.supervisor import ServoState
from service.scene import DEFAULT_SCENE
from service.sources import WavSourceConfig, make_source
from tests.helpers.recordings import IDENTIFY_S, SCENE_HOME, render, room_config, write_wav

HOME = SCENE_HOME


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Identification (1 s per source), then 2 s of the three sources at the start pose."""
    samples = render(room_config(DEFAULT_SCENE.start.to_pose()), [], 3 * IDENTIFY_S + 2.0)
    return write_wav(tmp_path_factory.mktemp("warm") / "start.wav", samples)


def wav_config(
    path: Path, realtime: bool = False, warm_lead_s: float = 0.002, band_coded: bool = False
) -> ServiceConfig:
    config = ServiceConfig(
        source=WavSourceConfig(path=path, block_size=512, realtime=realtime),
        n_sources=3,
        identification=IdentificationConfig(seconds_per_source=IDENTIFY_S),
    )
    supervisor = config.supervisor.model_copy(update={"warm_lead_s": warm_lead_s})
    tdoa = config.tdoa
    if band_coded:
        bands = ((300.0, 2500.0), (2500.0, 5000.0), (5000.0, 7800.0))
        settings = tdoa.tracker.model_dump() | {"mode": "band_coded", "source_bands_hz": bands}
        tracker = type(tdoa.tracker).model_validate(settings)
        tdoa = tdoa.model_copy(update={"tracker": tracker})
    return config.model_copy(update={"supervisor": supervisor, "tdoa": tdoa})


@pytest.mark.parametrize("band_coded", [False, True], ids=["identified", "band-coded"])
def test_warming_before_every_block_changes_no_hop(recording: Path, band_coded: bool) -> None:
    """Two pipelines over the same blocks, one warmed (twice) before each: every hop's tracks,
    decision and twist are the same, through identification and servoing."""
    config = wav_config(recording, band_coded=band_coded)
    with make_source(config.source) as source:
        blocks = list(iter(source.read, None))
    plain, warmed = build_pipeline(config, HOME), build_pipeline(config, HOME)
    assert len(warmed.tracker._gccs) == (3 if band_coded else 1)  # one front-end per band
    states = set()
    for block in blocks:
        warmed.warm(block.n_frames)
        warmed.warm(2 * block.n_frames)
        expected, got = plain.push(block), warmed.push(block)
        assert len(got) == len(expected)
        for a, b in zip(expected, got, strict=True):
            assert b.tracks == a.tracks
            assert b.servo.decision == a.servo.decision
            assert b.twist == a.twist
            states.add(a.servo.decision.state)
    assert (ServoState.IDENTIFYING in states) is not band_coded  # band-coded: no phase
    assert ServoState.SERVOING in states


def test_a_warm_up_runs_only_before_a_block_that_completes_a_hop(recording: Path) -> None:
    """Blocks of 320 frames, hops of 512: warm(320) says yes exactly before the blocks that
    complete a hop (the others only fill the ring: nothing to warm for)."""
    config = wav_config(recording).model_copy(
        update={"source": WavSourceConfig(path=recording, block_size=320)}
    )
    with make_source(config.source) as source:
        blocks = list(iter(source.read, None))
    pipeline = build_pipeline(config, HOME)
    said = [(pipeline.warm(block.n_frames), bool(pipeline.push(block))) for block in blocks]
    assert all(warmed == hop for warmed, hop in said)
    assert 0.5 * len(blocks) < sum(hop for _, hop in said) < 0.7 * len(blocks)  # 320 / 512


@pytest.mark.parametrize("lead", [0.002, 0.0])
def test_the_runner_warms_up_between_blocks_only_when_asked(recording: Path, lead: float) -> None:
    config = wav_config(recording, realtime=True, warm_lead_s=lead)
    statuses: list[dict] = []
    with make_source(config.source) as source:
        runner = PipelineRunner(
            source, build_pipeline(config, HOME), lambda _t: None, statuses.append,
            config.supervisor, status_every=1,
        )
        counters = runner.run(threading.Event())
    assert counters.end_reason == "end_of_stream"
    if lead:
        # at most one warm-up per block gap; on a loaded host the thread wakes too late for
        # many gaps, so only their presence and their size (one hop, not more) are asserted
        assert 1 <= counters.warm_ups <= counters.blocks_in
        assert counters.warm_s / counters.warm_ups < 0.1
    else:
        assert counters.warm_ups == 0
    assert statuses[-1]["runner"]["warm_ups"] == counters.warm_ups


def test_a_warm_up_that_raises_turns_warm_ups_off_and_the_run_goes_on(recording: Path) -> None:
    config = wav_config(recording, realtime=True)
    pipeline = build_pipeline(config, HOME)
    calls = []

    def broken_warm(frames: int) -> bool:
        calls.append(frames)
        raise RuntimeError("cache on fire")

    pipeline.warm = broken_warm  # type: ignore[method-assign]
    twists: list = []
    with make_source(config.source) as source:
        runner = PipelineRunner(source, pipeline, twists.append, None, config.supervisor)
        counters = runner.run(threading.Event())
    assert counters.end_reason == "end_of_stream"  # not pipeline_failed
    assert len(calls) == 1 and counters.warm_ups == 0
    assert counters.warm_error == "RuntimeError: cache on fire" and not counters.errors
    assert counters.hops > 100 and len(twists) > 100


def test_warm_ups_that_delay_the_blocks_are_turned_off(recording: Path) -> None:
    """A warm-up slower than its lead would delay every hop it precedes: after a few such
    overruns the runner stops warming and says why."""
    config = wav_config(recording, realtime=True)
    pipeline = build_pipeline(config, HOME)
    real_warm = pipeline.warm

    def slow_warm(frames: int) -> bool:
        time.sleep(0.004)  # twice the 2 ms lead
        return real_warm(frames)

    pipeline.warm = slow_warm  # type: ignore[method-assign]
    with make_source(config.source) as source:
        runner = PipelineRunner(source, pipeline, lambda _t: None, None, config.supervisor)
        counters = runner.run(threading.Event())
    assert counters.end_reason == "end_of_stream"
    assert counters.warm_ups == counters.warm_overruns == MAX_WARM_OVERRUNS + 1
    assert "overran" in counters.warm_error


def test_the_pipeline_identifies_with_the_configured_gap(recording: Path) -> None:
    """identification.gap_s reaches the pipeline's identification phases (0 = none)."""
    config = wav_config(recording)
    assert build_pipeline(config, HOME)._phases.gap_s == 0.0
    gapped = config.model_copy(update={
        "identification": IdentificationConfig(seconds_per_source=IDENTIFY_S, gap_s=0.3)})
    assert build_pipeline(gapped, HOME)._phases.gap_s == 0.3


def test_a_gap_without_an_identification_phase_is_a_warning(recording: Path, caplog) -> None:
    config = wav_config(recording, band_coded=True)
    gapped = config.model_copy(update={
        "identification": IdentificationConfig(seconds_per_source=IDENTIFY_S, gap_s=0.3)})
    with caplog.at_level("WARNING"):
        pipeline = build_pipeline(gapped, HOME)
    assert pipeline._phases is None
    assert "identification.gap_s = 0.3 s is unused" in caplog.text

"""A configuration that the audio contradicts is an error of one line, never a guess: a
schedule that does not fit the recording, a spacing shorter than the measured delays, a home
taught with other sources."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from service.cli import main
from service.config import ServiceConfig
from service.home import load_home, save_home
from service.pipeline.build import build_pipeline
from service.replay import replay_config
from service.scene import DEFAULT_SCENE
from service.sources import make_source
from service.tracking import Identity, SourceIdentity
from service.tracking.identification import SignatureError, check_same_sources
from tests.helpers.bad_inputs import write_home
from tests.helpers.recordings import SCENE_HOME, render, room_config, write_wav
from tests.tracking.conftest import far_field_mix

FS = 16000
TAUS = [-300e-6, 100e-6, 400e-6]


@pytest.fixture
def mix():
    return far_field_mix


def write_protocol(path: Path, mix, slot_s: float, silent_slot: int | None = None) -> None:
    """Each source alone for ``slot_s`` [s] in order (slot ``silent_slot``: noise only),
    then all together for 2 s."""
    n = round(slot_s * FS)
    parts = [mix([t], n, seed=i) for i, t in enumerate(TAUS)]
    if silent_slot is not None:
        noise = np.random.default_rng(4).standard_normal((n, 2)) * 0.01
        parts[silent_slot] = noise.astype(np.float32)
    parts.append(mix(TAUS, 2 * FS, seed=9))
    sf.write(str(path), np.concatenate(parts), FS, subtype="FLOAT")


def one_line_error(capsys, argv: list[str]) -> str:
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


def test_tdoa_with_slots_shorter_than_the_recording_s_says_so(tmp_path, mix, capsys) -> None:
    wav = tmp_path / "rec.wav"
    write_protocol(wav, mix, slot_s=2.0)
    err = one_line_error(capsys, ["tdoa", str(wav), "--sources", "3", "--spacing", "0.2",
                                  "--identify-seconds", "1", "--json"])
    assert "slots 1 and 2 heard the same source" in err


def test_tdoa_with_a_slot_that_holds_no_source_says_so(tmp_path, mix, capsys) -> None:
    wav = tmp_path / "rec.wav"
    write_protocol(wav, mix, slot_s=1.0, silent_slot=1)
    err = one_line_error(capsys, ["tdoa", str(wav), "--sources", "3", "--spacing", "0.2",
                                  "--identify-seconds", "1"])
    assert "slot 2 holds no source" in err


def test_tdoa_with_a_spacing_the_delays_contradict_says_so(tmp_path, mix, capsys) -> None:
    """400 us measured on a pair said to be 0.11 m apart (d / c = 321 us; the search reaches
    1.5 samples beyond, 414 us: delays beyond the reach are not measured at all)."""
    wav = tmp_path / "rec.wav"
    write_protocol(wav, mix, slot_s=1.0)
    err = one_line_error(capsys, ["tdoa", str(wav), "--sources", "3", "--spacing", "0.11",
                                  "--identify-seconds", "1"])
    assert "source 3 was identified at tau = 39" in err and "beyond d / c = 320.7 us" in err


def test_the_same_protocol_with_its_own_schedule_and_spacing_runs(tmp_path, mix, capsys) -> None:
    wav = tmp_path / "rec.wav"
    write_protocol(wav, mix, slot_s=2.0)
    assert main(["tdoa", str(wav), "--sources", "3", "--spacing", "0.2",
                 "--identify-seconds", "2"]) == 0


@pytest.mark.timeout(240)
def test_replay_of_2_s_slots_with_identify_seconds_1_is_one_line_and_exit_2(
        tmp_path, capsys) -> None:
    """The sources of the simulated room each alone for 2 s, replayed as if for 1 s: slot 2
    hears slot 1's source again; never a twist from permuted identities."""
    config = room_config(DEFAULT_SCENE.home.to_pose(), identification_s=2.0)
    wav = write_wav(tmp_path / "rec.wav", render(config, [], 7.5))
    home = tmp_path / "home.json"
    save_home(SCENE_HOME, home)
    err = one_line_error(capsys, ["replay", str(wav), "--home", str(home),
                                  "--identify-seconds", "1", "--out", str(tmp_path / "o.jsonl")])
    assert "slots 1 and 2 heard the same source" in err


def test_the_daemon_holds_with_reason_identification_on_a_schedule_the_audio_contradicts(
        tmp_path, mix) -> None:
    """The daemon's pipeline on 2 s slots identified as 1 s ones: no error ends it; from the
    hop where slot 2 is refused, every hop holds with reason 'identification', the error and
    what to fix in its detail, confidences 0; no twist is ever non-zero."""
    wav = tmp_path / "rec.wav"
    write_protocol(wav, mix, slot_s=2.0)
    home = load_home(write_home(tmp_path / "home.json"))
    config = replay_config(ServiceConfig(n_sources=3), wav, home, 1.0)
    pipeline = build_pipeline(config, home, hold_on_contradiction=True)
    with make_source(config.source) as source:
        hops = [hop for block in iter(source.read, None) for hop in pipeline.push(block)]
    assert "slots 1 and 2 heard the same source" in pipeline.contradiction
    assert "fix the configuration" in pipeline.contradiction
    assert not any(np.any(h.twist.as_array()) for h in hops)
    first = next(i for i, h in enumerate(hops) if h.servo.decision.reason.value != "identifying")
    held = hops[first:]
    assert 2.0 < held[0].tracks.time_s < 2.1 and len(held) > 100 and all(
        (h.servo.decision.state.value, h.servo.decision.reason.value) == ("hold", "identification")
        and h.servo.detail == pipeline.contradiction and not any(h.tracks.confidences())
        for h in held)


def _identity(spectra: list[np.ndarray]) -> Identity:
    sources = tuple(SourceIdentity(1e-4 * i, 1e-6, tuple(float(p) for p in s), 20)
                    for i, s in enumerate(spectra))
    return Identity(sources, tuple(float(f) for f in range(len(spectra[0]))), FS, 0.2)


def test_a_home_taught_with_other_sources_is_refused() -> None:
    bands = np.arange(1, 9, dtype=float)
    white, pink, bright = np.ones(8), 1.0 / bands, bands / 8.0
    taught = _identity([white, pink, bright])
    check_same_sources(_identity([2 * white, 0.5 * pink, bright]), taught)  # levels differ
    with pytest.raises(SignatureError, match="source 2 identified now does not sound like"):
        check_same_sources(_identity([white, bright, pink]), taught)  # in another order
    with pytest.raises(SignatureError, match="source 1"):
        check_same_sources(_identity([pink, pink, bright]), taught)  # another source
    flat = _identity([white, white, white])
    check_same_sources(_identity([white, white, white]), flat)  # white noise: all alike

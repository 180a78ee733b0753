"""``doctor`` checks what ``run`` needs, and ``run`` reports a missing source at once.

doctor finds the configured capture device as the source does (a FAIL line naming it and the
devices there are) and names the home file in its home errors; ``run`` finds the audio file,
the capture device and the home file's identities before it waits for its router, so these
user mistakes are one line and exit 2 at once, not a wait for a router that is not up.

Real CLI subprocesses, started together; the capture device is a real ALSA one (the ``file``
PCM plugin under a temporary HOME, as tests/sources/alsa_harness.py does), no hardware.
"""

from __future__ import annotations

import ctypes.util
import re
import socket
from pathlib import Path

import pytest
from bad_input_helpers import (
    CliResult,
    assert_one_line_error,
    cli_subprocess,
    finish,
    home_tau,
    noise,
    write_home,
    write_pcm16,
)

pytestmark = [
    pytest.mark.alsa,
    pytest.mark.skipif(
        ctypes.util.find_library("portaudio") is None, reason="libportaudio2 is not installed"
    ),
]

# a shared 2-core machine may be slow to start five interpreters; nothing waits that long
FINISH_S = 90.0  # [s]
# a peer that needs nobody: doctor's Zenoh check passes at once and is not what is tested
PEER_BUS = '[bus]\nmode = "peer"\nlisten = []\nconnect = []\n'


def _unused_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _alsa_home(home: Path) -> Path:
    """A HOME whose ALSA configuration has one capture device, 'mics' (over 'mics_raw')."""
    home.mkdir()
    infile = home / "silence.raw"
    infile.write_bytes(bytes(4 * 16000))
    (home / ".asoundrc").write_text(
        f'pcm.mics_raw {{ type file slave {{ pcm "null" }} file "/dev/null" '
        f'infile "{infile}" format "raw" }}\n'
        'pcm.mics { type plug slave { pcm "mics_raw" format S16_LE rate 16000 channels 2 } }\n'
    )
    return home


def _config(path: Path, source: str, bus: str = PEER_BUS, extra: str = "") -> Path:
    path.write_text(f"n_sources = 3\n[source]\n{source}\n{extra}{bus}")
    return path


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, CliResult]:
    folder = tmp_path_factory.mktemp("findings")
    env = {"HOME": str(_alsa_home(folder / "home"))}
    usb = _config(folder / "usb.toml", 'type = "alsa"\ndevice = "USB"')
    mics = _config(folder / "mics.toml", 'type = "alsa"\ndevice = "mics"',
                   extra="[identification]\nfrom_home = true\n")
    two = write_home(folder / "two_sources.json", tau_star_s=list(home_tau()[:2]),
                     tau_spread_s=[1e-6, 1e-6])
    bad_identity = write_home(folder / "bad_identity.json", identity={"sources": []})
    home = write_home(folder / "home.json")
    # a client whose router is not up: the old run logged that it waited for it, and ended
    # (exit 2, another message) only after connect_timeout_s
    no_router = (
        f'[bus]\nmode = "client"\nconnect = ["tcp/127.0.0.1:{_unused_port()}"]\n'
        "connect_timeout_s = 20.0\n"
    )
    missing_wav = _config(folder / "missing_wav.toml",
                          f'type = "wav"\npath = "{folder / "absent.wav"}"', no_router)
    usb_run = _config(folder / "usb_run.toml", 'type = "alsa"\ndevice = "USB"', no_router)
    noise_wav = write_pcm16(folder / "noise.wav", noise(1.0))
    from_home = _config(folder / "from_home.toml", f'type = "wav"\npath = "{noise_wav}"',
                        no_router, "[identification]\nfrom_home = true\n")
    started = {
        "doctor usb": cli_subprocess("doctor", "--config", str(usb), "--home", str(two), env=env),
        "doctor mics": cli_subprocess(
            "doctor", "--config", str(mics), "--home", str(bad_identity), env=env
        ),
        "run missing wav": cli_subprocess(
            "run", "--config", str(missing_wav), "--home", str(home), env=env
        ),
        "run missing device": cli_subprocess(
            "run", "--config", str(usb_run), "--home", str(home), env=env
        ),
        "run bad identity": cli_subprocess(
            "run", "--config", str(from_home), "--home", str(bad_identity), env=env
        ),
    }
    return {name: finish(proc, FINISH_S) for name, proc in started.items()}


def _lines(result: CliResult) -> dict[str, str]:
    """doctor's report: check name -> its first line (the indented lines that follow are
    details: the capture devices, the environment overrides)."""
    return {
        line.split(":")[0].split()[-1]: line
        for line in result.stdout.splitlines()
        if not line.startswith(" ")
    }


def test_doctor_fails_a_capture_device_that_run_would_not_find(
    results: dict[str, CliResult],
) -> None:
    result = results["doctor usb"]
    assert result.returncode == 1 and "Traceback" not in result.stderr, result
    lines = _lines(result)
    assert lines["source"] == (
        "FAIL source: capture device 'USB': No input device matching 'USB' "
        "(input devices: 'mics_raw', 'mics')"
    ), result.stdout
    # every check still reported
    assert set(lines) == {
        "environment", "config", "tracker", "portaudio", "source", "zenoh", "home"
    }
    assert lines["zenoh"].startswith("ok   zenoh: peer session, listen [], connect []")


def test_doctor_names_the_home_file_in_its_errors(results: dict[str, CliResult]) -> None:
    line = _lines(results["doctor usb"])["home"]
    assert re.fullmatch(r"FAIL home: /\S+/two_sources\.json: has 2 sources, the configuration 3",
                        line), line


def test_doctor_finds_a_device_that_is_there_and_checks_stored_identities(
    results: dict[str, CliResult],
) -> None:
    result = results["doctor mics"]
    assert result.returncode == 1 and "Traceback" not in result.stderr, result
    lines = _lines(result)
    assert lines["source"] == "ok   source: capture device 'mics'", result.stdout
    assert lines["home"].startswith("FAIL home: ") and "bad_identity.json: " in lines["home"]
    assert "malformed identity data" in lines["home"], lines["home"]


def test_run_reports_a_missing_audio_file_without_waiting_for_its_router(
    results: dict[str, CliResult],
) -> None:
    result = results["run missing wav"]
    assert result.returncode == 2, result
    assert_one_line_error(result, "run", "absent.wav: no such file")


def test_run_reports_a_missing_capture_device_without_waiting_for_its_router(
    results: dict[str, CliResult],
) -> None:
    result = results["run missing device"]
    assert result.returncode == 2, result
    assert_one_line_error(
        result, "run", "capture device 'USB': No input device matching 'USB'",
        "(input devices: 'mics_raw', 'mics')",
    )


def test_run_names_the_home_file_of_bad_stored_identities_at_once(
    results: dict[str, CliResult],
) -> None:
    result = results["run bad identity"]
    assert result.returncode == 2, result
    assert_one_line_error(result, "run", "bad_identity.json: malformed identity data")

"""Output paths that cannot be written, through real ``python -m service`` processes: one line
on stderr and exit 2 BEFORE the job runs (these used to be a traceback after the whole job).

Proof that the job did not run first: it prints nothing on stdout (the demo, the experiment
and the TDOA bench print as they go), and teach is asked for an hour of audio, which it could
not finish within the test's timeout. They run two at a time (imports cost seconds)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers.bad_inputs import CliResult, assert_one_line_error, run_all

pytestmark = [
    pytest.mark.timeout(300),  # the fixture runs every process: seconds each
    pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc (unwritable)"),
]

SIMULATION = Path(__file__).parents[2] / "deploy" / "config" / "simulation.toml"
# /proc refuses new entries even to root (who may write anywhere else)
UNWRITABLE_FILE = "/proc/aural-servo-nope.json"
UNWRITABLE_FOLDER = "/proc/aural-servo-nope"
TEACH_AN_HOUR = ("teach", "--config", str(SIMULATION), "--seconds", "3600",
                 "--sim-home", "3.1", "1.75", "10")


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("output_paths")
    (folder / "a_folder").mkdir()
    (folder / "a_file").write_text("not a folder\n")
    return folder


@pytest.fixture(scope="module")
def results(folder: Path) -> dict[str, CliResult]:
    return run_all(
        {
            "teach into a folder": (*TEACH_AN_HOUR, "--out", str(folder / "a_folder")),
            "teach into /proc": (*TEACH_AN_HOUR, "--out", UNWRITABLE_FILE),
            "demo into a file": ("demo", "--out", str(folder / "a_file")),
            "demo into /proc": ("demo", "--out", UNWRITABLE_FOLDER),
            "experiment into /proc": ("experiment", "fig3", "--quick", "--out", UNWRITABLE_FOLDER),
            "bench tdoa json into /proc": (
                "bench", "tdoa", "--quick", "--cases", "single", "--json", UNWRITABLE_FILE
            ),
        }
    )


def _refused_before_running(result: CliResult, command: str, *fragments: str) -> None:
    assert result.returncode == 2, result
    assert_one_line_error(result, command, *fragments)
    assert result.stdout == "", f"the job ran before the check: {result.stdout[:300]!r}"


def test_teach_into_an_existing_folder(results: dict[str, CliResult], folder: Path) -> None:
    _refused_before_running(results["teach into a folder"], "teach", "a_folder", "is a folder")
    assert not any((folder / "a_folder").iterdir())


def test_teach_where_no_file_can_be_created(results: dict[str, CliResult]) -> None:
    _refused_before_running(results["teach into /proc"], "teach", UNWRITABLE_FILE, "cannot write")


def test_demo_into_an_existing_file(results: dict[str, CliResult], folder: Path) -> None:
    _refused_before_running(results["demo into a file"], "demo", "a_file", "is not a folder")
    assert (folder / "a_file").read_text() == "not a folder\n"


def test_demo_where_no_folder_can_be_created(results: dict[str, CliResult]) -> None:
    _refused_before_running(
        results["demo into /proc"], "demo", UNWRITABLE_FOLDER, "cannot create this folder"
    )


def test_experiment_where_no_folder_can_be_created(results: dict[str, CliResult]) -> None:
    _refused_before_running(
        results["experiment into /proc"], "experiment", UNWRITABLE_FOLDER, "cannot create"
    )


def test_bench_tdoa_json_where_no_file_can_be_created(results: dict[str, CliResult]) -> None:
    _refused_before_running(
        results["bench tdoa json into /proc"], "bench tdoa", "--json", UNWRITABLE_FILE,
        "cannot write"
    )

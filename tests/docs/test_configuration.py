"""The configuration reference is the models' own, and every example loads as printed."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from service.cli import main as cli_main
from service.config import ServiceConfig, load_config
from service.config_example import EXAMPLES, example_toml
from service.config_reference import REFERENCE_PATH, main, reference_markdown, walk


def test_the_committed_reference_is_what_the_models_give() -> None:
    assert main(["--check"]) == 0, "run: aural-servo config --reference > " + str(REFERENCE_PATH)


def test_a_stale_reference_is_found(tmp_path: Path) -> None:
    stale = tmp_path / "reference.md"
    stale.write_text(reference_markdown().replace("`0.5`", "`0.6`", 1), encoding="utf-8")
    assert main(["--check", "--out", str(stale)]) == 1


def test_the_reference_lists_every_key_with_its_variable() -> None:
    text = reference_markdown()
    keys = list(walk(ServiceConfig, (), settable=True))
    assert len(keys) > 100
    for doc in keys:
        assert f"`{doc.key.rsplit('.', 1)[-1]}`" in text
        if "[]" not in doc.key:
            assert doc.variable == "AURAL_SERVO__" + doc.key.upper().replace(".", "__")
            assert f"`{doc.variable}`" in text
    gain = next(d for d in keys if d.key == "control.gain")
    assert (gain.type, gain.default) == ("float", str(ServiceConfig().control.gain))


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_an_example_loads_as_printed(name: str, tmp_path: Path, capsys: pytest.CaptureFixture,
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    for variable in [v for v in os.environ if v.upper().startswith("AURAL_SERVO__")]:
        monkeypatch.delenv(variable)
    assert cli_main(["config", "--example", name]) == 0
    printed = capsys.readouterr().out
    assert printed == example_toml(name)
    path = tmp_path / f"{name}.toml"
    path.write_text(printed, encoding="utf-8")
    config = load_config(path)
    data = tomllib.loads(printed)
    for section, values in EXAMPLES[name][1].items():  # what the example sets, it sets
        assert section in data
        if isinstance(values, dict):
            for key, value in values.items():
                if not isinstance(value, dict):
                    got = getattr(getattr(config, section), key)
                    assert getattr(got, "value", got) == (
                        tuple(value) if isinstance(value, list) else value), (section, key)
    written = [line for line in printed.splitlines() if line and not line.startswith("#")]
    assert len(written) > 80, "every key is written out"


def test_the_config_command_prints_the_reference() -> None:
    done = subprocess.run([sys.executable, "-m", "service", "config", "--reference"],
                          capture_output=True, text=True, timeout=60, check=True)
    assert done.stdout == REFERENCE_PATH.read_text(encoding="utf-8")

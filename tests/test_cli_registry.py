"""The command line imports the command it names, not every command's dependencies."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

PROBE = """
import json, sys
from service.cli import build_parser
parser = build_parser(sys.argv[1:])
commands = next(a for a in parser._actions if a.dest == "command").choices
benches = {}
if "bench" in commands:
    bench = commands["bench"]
    benches = next(a for a in bench._actions if a.dest == "bench").choices
ours = sorted(m for m in sys.modules if m.startswith(("service", "adapters")))
print(json.dumps({"commands": sorted(commands), "benches": sorted(benches), "modules": ours}))
"""


def _registered(*words: str) -> dict[str, list[str]]:
    done = subprocess.run([sys.executable, "-c", PROBE, *words], capture_output=True, text=True,
                          timeout=120, check=True)
    return json.loads(done.stdout)


def test_a_command_line_registers_only_the_command_it_names() -> None:
    seen = _registered("listen", "--count", "0")
    assert seen["commands"] == ["listen"]
    # the simulated base, the room and the compiled chain belong to other commands
    assert not [m for m in seen["modules"] if m.startswith(("adapters", "service.simulation",
                                                            "service.cli.cmd_base"))]


def test_bench_registers_only_the_benchmark_it_names() -> None:
    seen = _registered("bench", "bus", "--help-me")
    assert seen["commands"] == ["bench"] and seen["benches"] == ["bus"]
    assert "service.bench.bench_rooms" not in seen["modules"]


@pytest.mark.parametrize("words", [(), ("--version",), ("nosuchcommand",)])
def test_no_command_or_a_typo_registers_every_command(words: tuple[str, ...]) -> None:
    assert {"run", "teach", "bench", "listen", "demo"} <= set(_registered(*words)["commands"])


@pytest.mark.parametrize("words", [("bench",), ("bench", "nosuchbench")])
def test_bench_without_a_known_benchmark_registers_every_benchmark(words: tuple[str, ...]) -> None:
    assert {"tdoa", "rooms", "daemon", "bus"} <= set(_registered(*words)["benches"])

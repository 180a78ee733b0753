"""The laboratory extra: the runtime never imports its packages, and a laboratory command
without them says in one line which extra to install."""

from __future__ import annotations

import subprocess
import sys

from service.lab import INSTALL_LAB, LAB_PACKAGES

# What the robot's commands (run, replay, teach, base, router, demo) import: the command line
# with every command registered, as ``aural-servo`` starts, and the modules their handlers
# load when they run.
RUNTIME_IMPORTS = """
import importlib, sys
import service.cli
service.cli.build_parser()
for name in ("service.daemon", "service.replay", "service.demo", "service.pipeline.build",
             "service.pipeline.runner", "service.home", "service.bus", "adapters.runner",
             "adapters.sim_base", "service.sources.wav", "service.sources.sim_room",
             "service.sources.alsa", "service.simulation.closed_loop"):
    importlib.import_module(name)
print(" ".join(sorted({m.split(".")[0] for m in sys.modules} & set(sys.argv[1:]))))
"""

# The interpreter as a robot's install has it: the laboratory packages cannot be imported.
WITHOUT_LAB = "import sys\nfor name in sys.argv[1:]:\n    sys.modules[name] = None\n"


def test_the_runtime_commands_import_no_laboratory_package() -> None:
    out = subprocess.run([sys.executable, "-c", RUNTIME_IMPORTS, *LAB_PACKAGES],
                         capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == ""


def test_an_experiment_without_the_extra_names_it_in_one_line() -> None:
    script = WITHOUT_LAB + (
        "from service.cli import main\n"
        "sys.exit(main(['experiment', 'fig4', '--quick', '--out', '/nonexistent/never']))\n"
    )
    out = subprocess.run([sys.executable, "-c", script, *LAB_PACKAGES],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 1
    assert out.stdout == ""
    lines = out.stderr.splitlines()
    assert len(lines) == 1 and INSTALL_LAB in lines[0], out.stderr
    assert "matplotlib, tqdm, rir_generator are not installed" in lines[0]

"""``aural-servo bench NAME``: run one benchmark (figures printed, ratios side by side)."""

from __future__ import annotations

import argparse
import importlib

from service.cli import named_modules, words_after_command


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("bench", help="run a benchmark and print its figures")
    benches = parser.add_subparsers(title="benchmarks", dest="bench", metavar="NAME")
    benches.required = True
    for name in named_modules("service.bench", "bench_", words_after_command()):
        importlib.import_module(f"service.bench.{name}").register(benches)

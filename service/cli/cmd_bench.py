"""``aural-servo bench NAME``: run one benchmark (figures printed, ratios side by side)."""

from __future__ import annotations

import argparse
import importlib
import pkgutil

import service.bench


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("bench", help="run a benchmark and print its figures")
    benches = parser.add_subparsers(title="benchmarks", dest="bench", metavar="NAME")
    benches.required = True
    for info in sorted(pkgutil.iter_modules(service.bench.__path__), key=lambda m: m.name):
        if info.name.startswith("bench_"):
            importlib.import_module(f"service.bench.{info.name}").register(benches)

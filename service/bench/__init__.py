"""Benchmarks: scripts that print figures (never assert them), run as ``aural-servo bench NAME``.

Each module ``bench_<name>.py`` exposes ``register(subparsers)`` like a CLI command module.
"""

"""``aural-servo config``: print a complete, commented configuration that ``teach`` and ``run``
accept as printed, or (``--reference``) the reference of every key."""

from __future__ import annotations

import argparse

from service.config_example import EXAMPLES


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "config",
        help="print a complete, commented configuration (TOML) to start from",
        description="Print a complete, commented configuration (every key, its default and "
        "unit) to stdout: aural-servo config --example sim > sim.toml",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--example",
        choices=sorted(EXAMPLES),
        default="sim",
        help="; ".join(f"{name}: {title}" for name, (title, _) in EXAMPLES.items()),
    )
    parser.add_argument(
        "--reference",
        action="store_true",
        help="print the reference of every key (markdown: type, default, unit, allowed values, "
        "environment variable), as docs/configuration-reference.md holds it",
    )
    parser.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    if args.reference:
        from service.config_reference import reference_markdown
        print(reference_markdown(), end="")
        return 0
    from service.config_example import example_toml
    print(example_toml(args.example), end="")
    return 0

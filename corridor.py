"""The `corridor` command: one entry point that dispatches to the packages' own sub-commands.

Each package exposes ``register(subparsers)`` in its ``cli`` module; this file only collects them.
"""

from __future__ import annotations

import argparse
import importlib

# Packages that contribute sub-commands, in the order `corridor --help` lists them.
COMMAND_MODULES = ("agents.cli", "server.cli", "server.robot.cli", "analysis.cli", "bots.cli")


class CommandError(Exception):
    """A problem the user can fix: printed as one line, exit status 2, no traceback."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="corridor",
        description="Corridor: studies of implicit communication between people and AI agents.",
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args) or 0
    except CommandError as error:
        parser.exit(2, f"corridor {args.command}: error: {error}\n")
    except KeyboardInterrupt:
        parser.exit(130, "interrupted\n")

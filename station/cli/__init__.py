"""The ``occgrasp`` console script: one entry point, one module per group of subcommands.

Each module in ``COMMAND_MODULES`` exposes ``register(subparsers)`` which adds its verbs and
sets ``func`` (a callable taking the parsed args and returning an exit code). Heavy imports
(pydrake, torch) happen inside the verbs so ``occgrasp --help`` stays fast.
Exit codes: 0 success, 1 ran but failed (reason printed), 2 bad input.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

from perception.errors import InputError

COMMAND_MODULES = (
    "station.cli.demo",
    "station.cli.dataset",
    "station.cli.network",
    "station.cli.templates",
    "station.cli.detect",
    "station.cli.bench",
    "station.cli.evaluate",
)


def verb_group(subparsers: argparse._SubParsersAction, name: str,
               help: str) -> tuple[argparse.ArgumentParser, argparse._SubParsersAction]:
    """(group parser, its verbs) for a command with verbs (``occgrasp NAME VERB ...``); the
    chosen verb is ``args.<NAME>_command``."""
    parser = subparsers.add_parser(name, help=help)
    return parser, parser.add_subparsers(dest=f"{name}_command", metavar="VERB")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="occgrasp", description="Grasp partly occluded objects in a Drake station."
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        if importlib.util.find_spec(name) is None:
            continue
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand; returns (and exits with) its status code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        code = int(args.func(args) or 0)
    except InputError as err:
        print(f"occgrasp {args.command}: error: {err}", file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        code = 130
    if argv is None:
        sys.exit(code)
    return code

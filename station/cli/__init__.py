"""The ``occgrasp`` console script: one entry point, one module per group of subcommands.

Each module in ``COMMAND_MODULES`` exposes ``register(subparsers)`` which adds its verbs and
sets ``func`` (a callable taking the parsed args and returning an exit code). Heavy imports
(pydrake, torch) happen inside the verbs so ``occgrasp --help`` stays fast.
Exit codes: 0 success, 1 ran but failed (reason printed), 2 bad input. ``main`` is the one
place that maps the expected errors of bad input (``InputError``, file-system errors on the
user's paths, broken YAML or archives) to exit 2 with a one-line message; any other exception
is a bug and keeps its traceback (exit 1).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys
import zipfile

from core.errors import InputError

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


SEED_LIMIT = 2**63


def seed_int(text: str) -> int:
    """argparse type of a seed: an integer in [0, 2**63) (a bad one exits 2 naming the flag)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not 0 <= value < SEED_LIMIT:
        raise argparse.ArgumentTypeError(f"must be in [0, 2**63), got {value}")
    return value


def expected_errors() -> tuple[type[BaseException], ...]:
    """The exception types that mean bad input (exit 2), not a bug."""
    errors: tuple[type[BaseException], ...] = (InputError, OSError, zipfile.BadZipFile)
    try:
        import yaml
    except ImportError:  # PyYAML is a dependency; be safe for a bare install
        return errors
    return (*errors, yaml.YAMLError)


def describe_error(err: BaseException) -> str:
    """One line for an expected error, naming the path of a file-system error."""
    if isinstance(err, OSError) and err.filename:
        paths = " -> ".join(str(f) for f in (err.filename, err.filename2) if f)
        return f"{err.strerror or type(err).__name__}: {paths}"
    return str(err) or type(err).__name__


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's last flush raises nothing more."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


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
    verb = " ".join(v for v in (args.command, getattr(args, f"{args.command}_command", None))
                    if v)
    try:
        code = int(args.func(args) or 0)
    except BrokenPipeError as err:
        if err.filename is not None:
            print(f"occgrasp {verb}: error: {describe_error(err)}", file=sys.stderr)
            code = 2
        else:  # stdout closed by its reader (`| head`): every file is written; stop quietly
            _silence_stdout()
            code = 141  # 128 + SIGPIPE, what a shell reports for a killed writer
    except expected_errors() as err:
        print(f"occgrasp {verb}: error: {describe_error(err)}", file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        code = 130
    if argv is None:
        sys.exit(code)
    return code

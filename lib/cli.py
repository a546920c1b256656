"""The command line: ``python -m lib <command> [--help]``.

Each command lives in the module that owns its work; the module defines
``register(subparsers)``, which adds its sub-parser(s) and sets ``func`` (a callable taking the
parsed ``argparse.Namespace`` and returning an exit code). Errors of the
:class:`~lib.errors.RacecarError` family print one line to stderr and exit with code 2.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from lib.errors import RacecarError

COMMAND_MODULES = (
    "lib.data.cli",      # info, import-real
    "lib.sim.cli",       # drive
    "lib.train",         # train
    "lib.evaluate",      # evaluate
    "benchmarks",        # bench
)
"""Modules that register sub-commands, in the order of ``--help``."""


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every available sub-command."""
    parser = argparse.ArgumentParser(prog="python -m lib", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and name.startswith(exc.name):
                continue  # that part of the project is not built yet
            raise
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the command; return the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except RacecarError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130

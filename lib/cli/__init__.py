"""The command line: ``python -m lib <command> [--help]``.

Each command lives in the module that owns its work; the module defines
``register(subparsers)``, which adds its sub-parser(s) and sets ``func`` (a callable taking the
parsed ``argparse.Namespace`` and returning an exit code). Errors of the
:class:`~lib.errors.RacecarError` family print one line to stderr and exit with code 2.
"""
from __future__ import annotations

import argparse
import sys

from lib.cli import bench, data, drive, evaluate, train
from lib.errors import RacecarError

COMMAND_MODULES = (data, drive, train, evaluate, bench)
"""Modules that register sub-commands, in the order of ``--help``: info and import-real, drive,
train, evaluate, bench."""


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every available sub-command."""
    parser = argparse.ArgumentParser(prog="python -m lib", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_MODULES:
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

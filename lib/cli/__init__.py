"""The command line: ``python -m lib <command> [--help]``.

Each command lives in the module that owns its work; the module defines
``register(subparsers)``, which adds its sub-parser(s) and sets ``func`` (a callable taking the
parsed ``argparse.Namespace`` and returning an exit code). Errors of the
:class:`~lib.errors.RacecarError` family print one line to stderr and exit with code 2.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading

from lib.cli import bench, calibrate, dagger, data, drive, evaluate, record, train
from lib.errors import RacecarError

COMMAND_MODULES = (data, drive, record, train, dagger, evaluate, bench, calibrate)
"""Modules that register sub-commands, in the order of ``--help``: info and import-real, drive,
record-sets, train, dagger, evaluate, bench, calibrate."""


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr (exit code 2, no usage dump)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every available sub-command."""
    parser = OneLineParser(prog="python -m lib", description=__doc__.splitlines()[0])
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_MODULES:
        module.register(subparsers)
    return parser


def _terminate(signum, frame):
    """SIGTERM handler: unwind like Ctrl-C, so ``finally`` blocks clean up (temporary files, locks)."""
    raise KeyboardInterrupt(signal.Signals(signum).name)


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the command; return the exit code.

    A RacecarError prints one line and returns 2; Ctrl-C (SIGINT) or SIGTERM prints one line
    and returns 128 + the signal number (130, 143) once cleanup code has run.
    """
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if in_main else None
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        return int(args.func(args) or 0)
    except RacecarError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        term = exc.args == ("SIGTERM",)
        print("interrupted (SIGTERM)" if term else "interrupted", file=sys.stderr)
        return 128 + (signal.SIGTERM if term else signal.SIGINT)
    finally:
        if in_main:
            signal.signal(signal.SIGTERM, previous)

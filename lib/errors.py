"""The project's exception family: every bad-input error is a :class:`RacecarError`.

Each message names the file (or argument) and what is wrong with it, in one line; the command
line prints it to stderr and exits with code 2, without a traceback.
"""
from __future__ import annotations


class RacecarError(ValueError):
    """Base class of every bad-input error of racecar-il."""


class ConfigError(RacecarError):
    """A bad profile name, environment variable or setting."""


class BagError(RacecarError):
    """A drive log (bag or real folder) that cannot be read or written as asked."""


class DataError(RacecarError):
    """A data set that cannot be built from the logs given."""


class TrackError(RacecarError):
    """A track file that is malformed or not driveable."""


class CheckpointError(RacecarError):
    """A checkpoint that is corrupt, unsafe, or of another model."""


class OutputError(RacecarError):
    """An output path that cannot be written (a folder, under a file, read-only) or is in use."""


def one_line(main, argv=None) -> int:
    """``main(argv)`` with the project's one-line errors: a :class:`RacecarError` prints
    ``error: <message>`` on stderr and returns exit code 2 (the study modules' command lines;
    ``python -m lib`` does the same in :func:`lib.cli.main`)."""
    import sys
    try:
        return main(argv)
    except RacecarError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

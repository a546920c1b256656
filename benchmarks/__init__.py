"""Benchmarks that print numbers: ``python -m lib bench data|sim|models``.

Each ``benchmarks/<name>.py`` defines ``main(args) -> int`` and ``add_arguments(parser)``.
"""
from __future__ import annotations

import importlib

BENCHES = ("data", "sim", "models")
"""The benchmark modules, by name."""


def _run(args) -> int:
    module = importlib.import_module(f"benchmarks.{args.bench}")
    return module.main(args)


def register(subparsers) -> None:
    """Add the ``bench`` command."""
    p = subparsers.add_parser("bench", help="run a benchmark and print its numbers")
    p.add_argument("bench", choices=BENCHES, help="which benchmark")
    p.add_argument("--frames", type=int, default=None, help="frames (or steps) to time")
    p.add_argument("--threads", type=int, default=1, help="torch / OpenCV threads (default 1)")
    p.set_defaults(func=_run)

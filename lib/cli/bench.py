"""Benchmarks that print numbers: ``python -m lib bench data|sim|models|grid``.

Each module of :mod:`lib.bench` defines ``main(args) -> int``.
"""
from __future__ import annotations

from lib.bench import data, grid, models, sim

BENCHES = {"data": data.main, "sim": sim.main, "models": models.main, "grid": grid.main}
"""The benchmarks, by name."""


def _run(args) -> int:
    return BENCHES[args.bench](args)


def register(subparsers) -> None:
    """Add the ``bench`` command."""
    p = subparsers.add_parser("bench", help="run a benchmark and print its numbers")
    p.add_argument("bench", choices=tuple(BENCHES), help="which benchmark")
    p.add_argument("--frames", type=int, default=None, help="frames (or steps) to time")
    p.add_argument("--threads", type=int, default=1, help="torch / OpenCV threads (default 1)")
    p.set_defaults(func=_run)

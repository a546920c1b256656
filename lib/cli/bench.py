"""Benchmarks that print numbers: ``python -m lib bench data|sim|models|engines|grid|labels|train``.

Each module of :mod:`lib.bench` defines ``main(args) -> int``.
"""
from __future__ import annotations

from lib.bench import data, engines, grid, labels, models, sim
from lib.bench import train as train_bench
from lib.cli.train import int_arg
from lib.errors import ConfigError

BENCHES = {"data": data.main, "sim": sim.main, "models": models.main, "engines": engines.main,
           "grid": grid.main, "labels": labels.main, "train": train_bench.main}
"""The benchmarks, by name."""
FRAMES = {"data": (1, 1_000), "sim": (2, 100_000), "models": (1, 10_000), "engines": (1, 10_000),
          "grid": (1, 16), "labels": (10, 5_000), "train": (16, 10_000)}
"""Allowed ``--frames`` of each benchmark: data writes 0.7 MB raw frames into 6 temporary bags
(1000 frames: about 2 GB), sim times frames - 1 control periods, models and engines time one
call per frame, grid runs that many of its 16 conditions, labels records that many frames per
direction and expert, train times one epoch of that many samples per model."""
MAX_THREADS = 64
"""Largest ``--threads``."""


def _run(args) -> int:
    lo, hi = FRAMES[args.bench]
    if args.frames is not None and not lo <= args.frames <= hi:
        raise ConfigError(f"bench {args.bench} --frames {args.frames}: must be in {lo}..{hi}")
    return BENCHES[args.bench](args)


def register(subparsers) -> None:
    """Add the ``bench`` command."""
    p = subparsers.add_parser("bench", help="run a benchmark and print its numbers")
    p.add_argument("bench", choices=tuple(BENCHES), help="which benchmark")
    p.add_argument("--frames", type=int_arg(1, max(hi for _, hi in FRAMES.values())), default=None,
                   help="frames (or steps, or runs) to time: " +
                   ", ".join(f"{k} {lo}..{hi}" for k, (lo, hi) in FRAMES.items()))
    p.add_argument("--threads", type=int_arg(1, MAX_THREADS), default=1,
                   help=f"torch / OpenCV threads, 1..{MAX_THREADS} (default 1)")
    p.set_defaults(func=_run)

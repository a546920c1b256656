"""``python -m lib calibrate --real DIR [--out FILE]``: fit the renderer's calibration file.

Fits camera geometry, tape, floor, glare, lighting ranges, timing and PD latency on the two
training folders only (``config.REAL_TRAIN_DIRS`` under DIR, the authors' data root; the test and
October folders are for scoring and are never read) with
:func:`lib.study.calibration.build_calibration`, and writes FILE (default: the committed
``lib/sim/calibration.json``, which the renderer reads). Prints the file's path as its last line.

``python -m lib calibration-ablation [--steps a,b] [--export [FILE]]``: what each calibration
step buys (:mod:`lib.study.calibration_ablation`): the profile's training sets recorded with one
step undone, a CNN-LSTM trained on each and scored on the real test and October folders. Prints
one JSON row per step; ``--export`` also writes them (default docs/studies/calibration_ablation.json,
which notebook 03 shows).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from lib import config
from lib.errors import ConfigError
from lib.sim.calib import PATH
from lib.study.calibration import build_calibration


def _calibrate(args) -> int:
    root = Path(args.real)
    missing = [d for d in config.REAL_TRAIN_DIRS if not (root / d).is_dir()]
    if missing:
        raise ConfigError(f"{root}: not the authors' data root (no {', '.join(missing)})")
    out = Path(args.out)
    if out.exists() and out.is_dir():
        raise ConfigError(f"{out}: --out must be a file, and this is a folder")
    if not out.parent.is_dir():
        raise ConfigError(f"{out}: its folder {out.parent} does not exist")
    print(build_calibration(out, root=root, boot=args.boot, stride=args.stride, seed=args.seed))
    return 0


EXPORT_DEFAULT = config.ROOT / "docs" / "studies" / "calibration_ablation.json"
"""``--export``'s default file (lib.study.calibration_ablation.EXPORT_PATH)."""


def _ablation(args) -> int:
    from lib.study import calibration_ablation as ablation  # the study's imports only when it runs
    steps = ablation.check_steps([s.strip() for s in args.steps.split(",") if s.strip()])
    if config.real_data_root() is None:
        raise ConfigError("calibration-ablation scores on the real data: set RACECAR_REAL_DATA")
    profile = config.get_profile(args.profile)
    if args.export is not None:
        out = Path(args.export)
        if out.is_dir() or not out.parent.is_dir():
            raise ConfigError(f"{out}: --export must be a file in an existing folder")
    with config.torch_threads(args.threads):
        rows = ablation.run_ablation(steps, profile, progress=not args.quiet)
    for row in rows:
        print(json.dumps(row))
    if args.export is not None:
        print(ablation.export(rows, profile, Path(args.export)))
    return 0


def register(subparsers) -> None:
    """Add the ``calibrate`` command."""
    p = subparsers.add_parser("calibrate", help="fit the renderer's calibration on the real training folders",
                              description=__doc__.splitlines()[0],
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--real", required=True, metavar="DIR", help="the authors' data root (RACECAR_REAL_DATA)")
    p.add_argument("--out", default=str(PATH), metavar="FILE", help=f"the calibration file (default {PATH})")
    p.add_argument("--boot", type=int, default=12, help="bootstrap replicates of the camera fit (default 12)")
    p.add_argument("--stride", type=int, default=2, help="image statistics of every STRIDE-th frame (default 2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap and subsamples (default 0)")
    p.set_defaults(func=_calibrate)
    q = subparsers.add_parser("calibration-ablation", help="sim-to-real with one calibration step undone at a time",
                              description=__doc__.split("\n\n")[-1].strip(),
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    q.add_argument("--steps", default="calibrated,geometry,timing,jpeg,person,sheen,width",
                   help="comma-separated steps (default all: calibrated,geometry,timing,jpeg,person,sheen,width)")
    q.add_argument("--profile", choices=tuple(config.PROFILES),
                   help="sizes of the sets and the training (default: $RACECAR_PROFILE or default)")
    q.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    q.add_argument("--export", nargs="?", const=str(EXPORT_DEFAULT), default=None, metavar="FILE",
                   help="also write the rows to FILE (default docs/studies/calibration_ablation.json)")
    q.add_argument("--quiet", action="store_true", help="no progress bars")
    q.set_defaults(func=_ablation)

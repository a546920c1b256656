"""``python -m lib calibrate --real DIR [--out FILE]``: fit the renderer's calibration file.

Fits camera geometry, tape, floor, glare, lighting ranges, timing and PD latency on the two
training folders only (``config.REAL_TRAIN_DIRS`` under DIR, the authors' data root; the test and
October folders are for scoring and are never read) with
:func:`lib.study.calibration.build_calibration`, and writes FILE (default: the committed
``lib/sim/calibration.json``, which the renderer reads). Prints the file's path as its last line.
"""
from __future__ import annotations

import argparse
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

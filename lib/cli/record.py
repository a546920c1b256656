"""``python -m lib record-sets --out DIR``: the profile's simulated data sets as bags under DIR.

Writes (or reuses, when DIR's manifest says they are current) ``pd_train``, ``pd_test``,
``human_ccw`` and ``human_cw``, both lenses, as recorded by :func:`lib.study.recording.ensure_datasets`,
and prints one JSON object ``{set name: [bag paths]}`` as its last line.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from lib import config
from lib.errors import ConfigError
from lib.sim.track import load_track
from lib.study.recording import ensure_datasets


def _record_sets(args) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: --out must be a folder, and this is a file")
    parent = next((p for p in (out, *out.parents) if p.exists()), None)
    if parent is None or not parent.is_dir():
        raise ConfigError(f"{out}: its parent {parent} is not a folder")
    profile = config.get_profile(args.profile)
    load_track(args.track)                      # a bad track: one line before any work
    sets = ensure_datasets(profile, track=args.track, force=args.force, root=out)
    print(json.dumps({name: [str(p) for p in paths] for name, paths in sets.items()}))
    return 0


def register(subparsers) -> None:
    """Add the ``record-sets`` command."""
    p = subparsers.add_parser("record-sets", help="record the profile's simulated data sets",
                              description=__doc__.splitlines()[0],
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help="folder for the bags and their manifest")
    p.add_argument("--profile", choices=tuple(config.PROFILES),
                   help="sizes of the sets (default: $RACECAR_PROFILE or default)")
    p.add_argument("--track", default="paper", help="built-in track name or track JSON path")
    p.add_argument("--force", action="store_true", help="record again even when current")
    p.set_defaults(func=_record_sets)

"""``python -m lib dagger``: DAgger with the authors' PD as the expert; writes the last iteration's checkpoint.

The run's bags, per-iteration checkpoints and state go in ``<out stem>.dagger/`` beside
``--out``; an interrupted run (Ctrl-C, SIGTERM) continues at its first unfinished iteration
when the same command is run again. The checkpoint at ``--out`` is what ``python -m lib
evaluate --model`` and ``python -m lib drive --controller model:`` take.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from lib import config
from lib.cli.train import int_arg
from lib.learning.train import check_out
from lib.models import MODEL_NAMES
from lib.sim.track import load_track
from lib.sim.trackgen import track_spec
from lib.study.dagger import MAX_ITERATIONS, run_dagger, run_dir_for


def _cmd_dagger(args) -> int:
    out = check_out(args.out)                 # bad paths and tracks: one line before any work
    load_track(track_spec(args.track))
    profile = config.get_profile(args.profile)
    state = {"iteration": None}

    def hook(stage: str, i: int) -> None:
        state["iteration"] = i

    try:
        rows = run_dagger(args.model, out, profile, iterations=args.iterations, track=args.track,
                          workers=args.workers, closed_loop=not args.no_closed_loop,
                          progress=not args.quiet, hook=hook, log=print)
    except KeyboardInterrupt:
        if state["iteration"] is not None:
            print(f"DAgger interrupted in iteration {state['iteration']}: run the same command "
                  f"again to continue there (state in {run_dir_for(out)})", flush=True)
        raise
    last = rows[-1]
    print(f"checkpoint: {out} (iteration {last['iteration']}; run folder {run_dir_for(out)})")
    if args.json:
        print(json.dumps(rows, allow_nan=False))
    return 0


def register(subparsers) -> None:
    """Add ``dagger`` to the command line."""
    p = subparsers.add_parser("dagger", help="train a model with DAgger (the PD as the expert)",
                              description=__doc__.splitlines()[0],
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=True, choices=MODEL_NAMES)
    p.add_argument("--out", required=True, type=Path, metavar="PATH.pt")
    p.add_argument("--iterations", type=int_arg(1, MAX_ITERATIONS),
                   help=f"iterations, iteration 0 (behaviour cloning) included (1..{MAX_ITERATIONS}; "
                   "default: the profile's dagger_iterations)")
    p.add_argument("--track", default="paper",
                   help="rollout track besides the profile's random ones: built-in name, JSON path "
                   "or random:SEED (closed-loop success is measured on the paper track)")
    p.add_argument("--profile", choices=tuple(config.PROFILES),
                   help="run sizes (default: $RACECAR_PROFILE or default)")
    p.add_argument("--workers", type=int_arg(1, 64), default=2,
                   help="processes for the rollouts and closed-loop runs (default 2)")
    p.add_argument("--no-closed-loop", action="store_true",
                   help="skip the closed-loop evaluation of each iteration")
    p.add_argument("--json", action="store_true", help="print the metrics rows as JSON at the end")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_dagger)


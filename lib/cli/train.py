"""``python -m lib train``: fit a model on drive logs and print its validation metrics."""
from __future__ import annotations

import argparse
from pathlib import Path

from lib import config
from lib.cli.data import add_topic_arguments, topic_options
from lib.data.sources import CAMERAS, load_logs
from lib.errors import ConfigError
from lib.learning.train import SEED_MAX, fit
from lib.models import MODEL_NAMES
from lib.models.pilotnet import NODE_MODES, ODE_METHODS, VARIANTS
from lib.progress import interactive
from lib.study.october import parse_span, time_span

MAX_EPOCHS = 10_000
"""Largest ``--epochs`` (the paper trains 15 to 100)."""


def int_arg(lo: int, hi: int):
    """An argparse type: an integer in ``lo..hi`` (bounds included), else a one-line error.

    Shared by the commands that take counts and seeds (``train``, ``bench``).
    """
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text}: must be in {lo}..{hi}")
        return value
    parse.__name__ = "integer"
    return parse


def spanned(args) -> list:
    """``args.data`` as paths, or — with ``--span A:B`` — as DriveLogs cut to the fractions
    [A, B) of each log's time span (shared by ``train`` and ``evaluate``)."""
    if args.span is None:
        return list(args.data)
    start, end = parse_span(args.span)
    logs = load_logs(list(args.data), args.camera, False, 0, **topic_options(args))
    return [time_span(log, start, end) for log in logs]


def add_span_argument(p) -> None:
    """``--span A:B``: use only the fractions [A, B) of each log's time span."""
    p.add_argument("--span", metavar="START:END",
                   help="use only these fractions of each log's time span, e.g. 0:2/3 to train "
                        "and 2/3:1 to test on one recording (the paper's CNN protocol)")


def _cmd_train(args) -> int:
    """``python -m lib train``: fit a model on drive logs and print its validation metrics."""
    cfg = {}
    for flag, key, model in (("variant", "variant", "cnn_lstm"), ("mode", "mode", "cnn_node"),
                             ("solver", "method", "cnn_node")):
        value = getattr(args, flag)
        if value is not None:
            if args.model != model:
                raise ConfigError(f"--{flag} applies to {model} only, not {args.model}")
            cfg[key] = value
    profile = config.get_profile(args.profile)
    data = spanned(args)
    res = fit(args.model, cfg, data, profile, args.out, camera=args.camera,
              topics=topic_options(args),
              augment=args.augment, epochs=args.epochs, seed=args.seed, resume=not args.fresh,
              progress=not args.quiet and interactive())  # no bar fragments in logs or pipes
    m = res.val_metrics
    done = f"resumed at epoch {res.resumed_from}" if res.resumed_from else "fresh start"
    print(f"{args.model} ({profile.name} profile, {done}): best epoch {res.best_epoch}/"
          f"{res.history[-1]['epoch']}, validation MSE {m['mse']:.3e} rad^2, RMSE "
          f"{m['rmse_deg']:.2f} deg, {m['within_5deg']:.1f} % within 5 deg (n={m['n']})")
    print(f"checkpoint: {res.checkpoint}  (resumable state: {res.last_state})")
    return 0


def register(subparsers) -> None:
    """Add ``train`` to the command line."""
    p = subparsers.add_parser("train", help="train a steering model on drive logs",
                              description="Train cnn | cnn_lstm | cnn_node on bags or real folders "
                              "(85/15 seeded split, Adam, MSE); resumes an interrupted run.")
    p.add_argument("--model", required=True, choices=MODEL_NAMES)
    p.add_argument("--data", required=True, nargs="+", type=Path, metavar="BAG_OR_FOLDER")
    p.add_argument("--out", required=True, type=Path, metavar="PATH.pt")
    p.add_argument("--profile", choices=tuple(config.PROFILES),
                   help="run sizes and hyper-parameters (default: $RACECAR_PROFILE or default)")
    p.add_argument("--camera", choices=CAMERAS, default="both")
    add_topic_arguments(p)
    add_span_argument(p)
    p.add_argument("--variant", choices=VARIANTS, help="cnn_lstm: true sequence or stacked frames")
    p.add_argument("--solver", choices=ODE_METHODS, help="cnn_node: fixed-step ODE solver")
    p.add_argument("--mode", choices=NODE_MODES, help="cnn_node: (a) evolved feature, (b) ODE-RNN")
    p.add_argument("--epochs", type=int_arg(1, MAX_EPOCHS),
                   help=f"override the profile's epochs (1..{MAX_EPOCHS})")
    p.add_argument("--seed", type=int_arg(0, SEED_MAX), help=f"override the profile's seed (0..{SEED_MAX})")
    p.add_argument("--augment", action=argparse.BooleanOptionalAction, default=None,
                   help="x3 brightness augmentation of the training split (default: cnn only)")
    p.add_argument("--fresh", action="store_true", help="ignore a saved state; train from scratch")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bars (there are none when stderr is not a terminal)")
    p.set_defaults(func=_cmd_train)

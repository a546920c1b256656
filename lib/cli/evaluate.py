"""``python -m lib evaluate``: score a checkpoint on drive logs."""
from __future__ import annotations

import json
from pathlib import Path

from lib.cli.data import add_topic_arguments, topic_options
from lib.cli.train import add_span_argument, spanned
from lib.data.sources import CAMERAS
from lib.errors import DataError
from lib.learning.evaluate import WITHIN_DEG, evaluate_checkpoint
from lib.models.checkpoint import read_checkpoint
from lib.progress import interactive


def _cmd_evaluate(args) -> int:
    """``python -m lib evaluate``: score a checkpoint on drive logs."""
    if args.span is not None:
        read_checkpoint(args.model)  # a bad checkpoint fails before any data is read
    result = evaluate_checkpoint(args.model, spanned(args), camera=args.camera,
                                 progress=not args.json and interactive(),
                                 topics=topic_options(args))
    if args.json:
        try:
            text = json.dumps(result, indent=1, allow_nan=False)  # NaN is not JSON: never print it
        except ValueError:
            raise DataError(f"{args.model}: a metric is NaN or infinite; not printed as JSON") from None
        print(text)
    else:
        print(f"{result['model_name']} {args.model} on {result['data']}: MSE {result['mse']:.3e} "
              f"rad^2, RMSE {result['rmse_deg']:.2f} deg, {result['within_5deg']:.1f} % within "
              f"{WITHIN_DEG:g} deg (n={result['n']})")
    return 0


def register(subparsers) -> None:
    """Add ``evaluate`` to the command line."""
    p = subparsers.add_parser("evaluate", help="score a checkpoint on drive logs",
                              description="MSE, RMSE and %% within 5 degrees of a checkpoint on "
                              "bags or real folders, with the checkpoint's own preprocessing.")
    p.add_argument("--model", required=True, type=Path, metavar="PATH.pt")
    p.add_argument("--data", required=True, nargs="+", type=Path, metavar="BAG_OR_FOLDER")
    p.add_argument("--camera", choices=CAMERAS, default="both")
    add_topic_arguments(p)
    add_span_argument(p)
    p.add_argument("--json", action="store_true", help="print the metrics as JSON")
    p.set_defaults(func=_cmd_evaluate)

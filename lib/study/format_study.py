"""The simulated frames in the real files' format: a side study of issue 12.

The authors' real frames are 224x224 JPEG files: each 640x360 ZED frame cut to rows 180:360,
squashed to 224x224, *then* compressed (quality 85 by the files' quantisation tables,
docs/DECISIONS.md "Calibrated camera and appearance"). The recorded sets compress their frames
at the full 640x360 when they are written (the recorder's side) and reach the model squashed
afterwards: their 8x8 blocks and half-resolution colour planes shrink with the squash to about a
third of the real files' scale, so the models train on frames with finer compression artefacts
and sharper colour edges than the real frames they are scored on (:mod:`lib.study.detector_view`
measures what this does to the thin far tape and the detector's jitter).

Rows in the calibration ablation's format (:mod:`lib.study.timing_study`: a CNN-LSTM with
``cnn_lstm_sim``'s recipe, scored on the real test folder and the October folder, each training
seed against the calibrated row of the same seed):

- ``real_format_raw``: the ablation's raw-frame sets (its ``jpeg`` step: no compression at
  640x360), every frame squashed and then JPEG q85 at 224x224 — the authors' chain;
- ``real_format_twice``: the calibrated sets (JPEG at 640x360), squashed and compressed again at
  224x224.

``python -m lib.study.format_study [--sources raw twice] [--seeds 0 1] [--calibrated] [--export
[FILE]] [--append]`` runs them (about 15 CPU minutes per row in the default profile) and writes
``docs/studies/format_study.json``. Nothing in the recorded sets or the notebooks' models changes.
"""
from __future__ import annotations

import argparse
import json
import platform
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from lib import cache, config
from lib.config import Profile, get_profile
from lib.data.dataset import to_real_format
from lib.errors import ConfigError, one_line
from lib.io import atomic_write
from lib.progress import tqdm
from lib.study import calibration_ablation as ab
from lib.study import timing_study as ts
from lib.study.recording import RECORDING_CODE, data_version

JPEG_QUALITY = 85
"""The real files' JPEG quality (their quantisation tables)."""
EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "format_study.json"
"""Where ``--export`` writes the rows."""
SOURCES = {"raw": ("jpeg", "the ablation's raw-frame sets, squashed, then JPEG q85 at 224x224 "
                            "(the authors' chain)"),
           "twice": ("calibrated", "the calibrated sets (JPEG at 640x360), squashed, then JPEG "
                                   "q85 again at 224x224")}
"""Row source -> (the ablation step whose recorded sets it uses, what the row changes)."""


def real_format(images: np.ndarray, quality: int = JPEG_QUALITY) -> np.ndarray:
    """(N, H, W, 3) uint8 camera frames -> (N, 224, 224, 3) as the real files hold them: each
    squashed (:func:`lib.data.dataset.to_real_format`), then a JPEG round trip at ``quality``."""
    if not 1 <= int(quality) <= 100:
        raise ConfigError(f"JPEG quality {quality!r}: expected 1-100")
    out = np.empty((len(images), config.REAL_SIZE, config.REAL_SIZE, 3), np.uint8)
    for i, img in enumerate(images):
        ok, buf = cv2.imencode(".jpg", to_real_format(img), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        if not ok:
            raise ConfigError(f"frame {i}: JPEG encoding failed")
        out[i] = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return out


def real_format_logs(logs: list, quality: int = JPEG_QUALITY) -> list:
    """Each DriveLog with its images in the real files' format (:func:`real_format`)."""
    return [replace(lg, images=real_format(lg.images, quality)) for lg in logs]


def check_sources(names) -> list[str]:
    """``names`` if each is a key of :data:`SOURCES`, else ConfigError."""
    bad = [n for n in names if n not in SOURCES]
    if bad:
        raise ConfigError(f"unknown source {bad[0]!r}: expected one of {', '.join(SOURCES)}")
    return list(names)


def run_format(source: str, profile: Profile | None = None, real_root: Path | None = None,
               progress: bool = True, seed: int | None = None) -> dict:
    """One row: the sets of :data:`SOURCES` ``source`` with every training frame in the real
    files' format, trained and scored as every timing-study row (``step`` =
    ``real_format_<source>``)."""
    (source,) = check_sources([source])
    step, what = SOURCES[source]
    name = f"real_format_{source}"
    return ts.study_row(name, what, lambda p: ab.step_sets(step, p), name, profile, real_root,
                        progress, seed,
                        transform=real_format_logs)


def export(rows: list[dict], profile: Profile, path: Path = EXPORT_PATH) -> Path:
    """Write ``rows`` with how they were made to ``path`` (JSON, atomically)."""
    doc = {"study": "the simulated frames in the real files' format (lib.study.format_study)",
           "command": "python -m lib.study.format_study --export", "profile": profile.name,
           "data_version": data_version(profile),
           "code_version": cache.code_version((*RECORDING_CODE, "study/format_study.py")),
           "python": platform.python_version(), "rows": rows}
    atomic_write(Path(path), json.dumps(doc, indent=1) + "\n")
    return Path(path)


def main(argv=None) -> int:
    """The study's command line: one JSON line per row."""
    p = argparse.ArgumentParser(prog="python -m lib.study.format_study", description=__doc__.split("\n")[0])
    p.add_argument("--sources", nargs="*", default=list(SOURCES), metavar="SOURCE",
                   help=f"rows to run: {', '.join(SOURCES)} (default all)")
    ts.add_row_arguments(p, EXPORT_PATH)
    args = p.parse_args(argv)
    sources = check_sources(args.sources)
    profile = get_profile(args.profile)
    if config.real_data_root() is None:
        raise ConfigError("the format study scores on the real data: set RACECAR_REAL_DATA")
    seeds = args.seeds or [profile.seed]
    runs = ([("calibrated", s) for s in seeds] if args.calibrated else []) + [
        (src, s) for src in sources for s in seeds]
    if not runs:
        raise ConfigError("nothing to run: give --sources or --calibrated")
    rows = []
    for what, seed in tqdm(runs, desc="format study"):
        rows.append(ts.calibrated_row(profile, seed=seed) if what == "calibrated"
                    else run_format(what, profile, seed=seed))
        print(json.dumps(rows[-1], default=str), flush=True)
    if args.append and args.export is not None:
        rows = ts.merged_rows(Path(args.export), rows, "python -m lib.study.format_study --export")
    rows = ts.with_ratios(rows)
    if args.export is not None:
        print(export(rows, profile, Path(args.export)))
    return 0


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    raise SystemExit(_cli())


__all__ = ["JPEG_QUALITY", "SOURCES", "real_format", "real_format_logs", "check_sources", "run_format",
           "export", "main"]

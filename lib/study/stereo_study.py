"""The stereo study: the pair measured on the floor (:mod:`lib.study.stereo_geometry`) on the real
training runs and a recorded set, what the measured heights imply, and probes that record the
training sets with the measured camera and score the sim-to-real CNN-LSTM on them (a side study of
issue 12's camera calibration).

- :func:`probe_specs` turns the pooled real fit into probes: ``shift`` (the right lens turned as
  the floor corners say), ``height+shift`` (also the corners' height, the tape widened with it),
  ``tape shift`` (the right lens turned by the gap between the real and the simulated tape
  disparity at row 300);
- :func:`run_probe` records the profile's training sets inside
  :func:`lib.study.stereo_geometry.right_lens_shift` (and a :class:`lib.study.recording.Undo`
  for the height and the tape width), trains the calibration ablation's CNN-LSTM on them at a
  training seed and scores it on the real test folder (both lenses and each lens) and the
  October folder; :func:`calibrated_row` scores the calibrated sets the same way;
- :func:`height_checks` gives, per candidate height, the tape width the renderer's fitted image
  widths mean and the car's speed read from the floor's flow on the real runs.

``python -m lib.study.stereo_study [--frames 400] [--probes NAME ...] [--seeds 0 1 2] [--export]``
prints one JSON object per fit and probe row (``--export`` writes
``docs/studies/stereo_geometry.json``). A retrained CNN-LSTM's sim-to-real MSE moves by tens of
per cent with its training seed alone, so every probe and the calibrated row are trained at each
seed of ``--seeds``. Real runs come from the two training folders only
(``config.REAL_TRAIN_DIRS``); the test and October folders only score.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from lib import config
from lib.errors import ConfigError, DataError, one_line
from lib.io import atomic_write
from lib.study.calibration_features import check_fit_folder
from lib.study.stereo_geometry import (corrected, fit_data, folder_data, implied_geometry, real_fit,
                                       right_lens_shift, set_stereo, walls_above_crops)

EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "stereo_geometry.json"
"""Where ``--export`` writes the study."""
PROBE_NAMES = ("shift", "height+shift", "tape shift")
"""The probes of :func:`probe_specs`, in the order the study runs them."""


def probe_specs(fit: dict, sim_fit: dict | None = None) -> dict:
    """The probes of :func:`run_probe` from the pooled real fit: ``shift`` moves only the right
    lens's principal point as the floor corners imply; ``height+shift`` also raises the camera to
    the corners' implied height and widens the tape by the same factor (a level camera's image of the floor is unchanged when the
    height and every floor length scale together, so the fitted tape widths in the image stay).

    ``sim_fit``: :func:`set_stereo` of a recorded set; its slope against the renderer's own
    baseline / height corrects the pipeline's bias on the real slope (about 1.6 % high), and
    with the tape's disparity of both (:func:`tape_disparity`) ``tape shift`` moves the right
    lens's principal point by the gap between the real and the simulated tape disparity at row
    300 (the renderer's height kept)."""
    from lib.sim.camera import GEOMETRY
    from lib.sim.track import load_track
    g = implied_geometry(corrected(fit, sim_fit))
    width = load_track("paper").line_width
    specs = {"shift": {"right_shift_px": round(g["right_shift_px"], 1)},
             "height+shift": {"right_shift_px": round(g["right_shift_px"], 1),
                              "height_m": round(g["height_m"], 4),
                              "tape_width_m": round(width * g["height_m"] / GEOMETRY.height, 4)}}
    if sim_fit is not None and "tape" in fit and "tape" in sim_fit:
        gap = fit["tape"]["disparity_at_row_300_px"] - sim_fit["tape"]["disparity_at_row_300_px"]
        specs["tape shift"] = {"right_shift_px": round(-gap, 1)}
    return specs


def scoring_root(real_root) -> Path:
    """``real_root`` or the configured real-data root (ConfigError when neither is set)."""
    root = real_root or config.real_data_root()
    if root is None:
        raise ConfigError("the stereo probes score on the real data: set RACECAR_REAL_DATA")
    return Path(root)


def lens_scores(ckpt: Path, root: Path, profile) -> dict:
    """Sim-to-real MSE of a checkpoint on each lens of the real test folder, rad²."""
    from lib.study.protocol import real_results
    res = real_results(ckpt, Path(root), profile)
    return {"test_left_mse_rad2": res["test, left lens"]["mse"],
            "test_right_mse_rad2": res["test, right lens"]["mse"]}


def run_probe(name: str, spec: dict, profile=None, real_root=None, progress: bool = True,
              seed: int | None = None) -> dict:
    """Record the profile's training sets with ``spec`` (``right_shift_px``, optional ``height_m``,
    ``tape_width_m`` and ``wall_top_m``, :func:`lib.study.stereo_geometry.walls_above_crops`), train the calibration ablation's CNN-LSTM on them at training ``seed``
    (None: the profile's) and score it on the real test folder (both lenses, each lens) and the
    October folder -> one row (:func:`lib.study.timing_study.study_row`'s, plus ``probe``)."""
    from lib.sim.camera import GEOMETRY
    from lib.study import timing_study as ts
    from lib.study.recording import Undo, ensure_datasets
    profile = profile or config.get_profile()
    root = scoring_root(real_root)
    tag = "stereo-" + "_".join(f"{k}{v:g}" for k, v in sorted(spec.items()))
    undo = Undo(geometry=replace(GEOMETRY, height=spec["height_m"]) if "height_m" in spec else None,
                tape_width_m=spec.get("tape_width_m"))

    def make_sets(p):
        with right_lens_shift(spec.get("right_shift_px", 0.0)), walls_above_crops(spec.get("wall_top_m")):
            return ensure_datasets(p, root=config.data_dir() / p.name / "stereo_probe" / tag, undo=undo)
    seed = profile.seed if seed is None else int(seed)
    row = ts.study_row(tag, f"the stereo probe {name}", make_sets, tag, profile, root, progress, seed)
    return {"probe": name, **spec, **row, **lens_scores(ts.row_checkpoint(profile, tag, seed), root, profile)}


def calibrated_row(profile=None, real_root=None, progress: bool = True, seed: int | None = None) -> dict:
    """The calibrated sets' row at training ``seed`` (the profile's: ``cnn_lstm_sim``, read back),
    scored as :func:`run_probe` scores (:func:`lib.study.timing_study.calibrated_row`)."""
    from lib.study import timing_study as ts
    profile = profile or config.get_profile()
    root = scoring_root(real_root)
    seed = profile.seed if seed is None else int(seed)
    row = ts.calibrated_row(profile, root, progress, seed)
    return {"probe": "as calibrated", "right_shift_px": 0.0, **row,
            **lens_scores(ts.row_checkpoint(profile, None, seed), root, profile)}


def height_checks(heights_m: dict, real_root, profile=None) -> list[dict]:
    """Two consequences of each camera height of ``heights_m`` ({name: m}) that the stereo fits
    do not use -> one row per height (and one for the renderer's own): the tape width the
    renderer's fitted image widths then mean (the track's width scaled by the height), and the
    car's speed read from the floor's optical flow (:func:`lib.study.tape_ahead.floor_speed`,
    median, m/s) on each real training run; the recorded ``pd_train``, read at the renderer's
    height, was driven at ``config.SPEED_LOW`` (the reading's own bias)."""
    from lib.data.real import read_real_folder
    from lib.data.sources import load_logs
    from lib.sim.camera import GEOMETRY
    from lib.sim.track import load_track
    from lib.study.format_study import real_format
    from lib.study.recording import ensure_datasets
    from lib.study.tape_ahead import floor_speed
    heights = {"renderer": GEOMETRY.height, **{k: float(v) for k, v in heights_m.items()}}
    for name, h in heights.items():
        if not (math.isfinite(h) and 0.05 < h < 1.0):
            raise ConfigError(f"height_checks: height {name} = {h!r} m outside 0.05..1")

    def in_order(log, to_crops=None):
        """A run's crops and stamps (s) in time order."""
        order = np.argsort(log.stamps_ns, kind="stable")
        crops = log.images[order] if to_crops is None else to_crops(log.images[order])
        return crops, log.stamps_ns[order] / 1e9

    def speed(run, h):
        return float(np.median(floor_speed(*run, replace(GEOMETRY, height=h))))
    runs = {}
    for folder in config.REAL_TRAIN_DIRS:
        check_fit_folder(Path(real_root) / folder)
        runs[Path(folder).name] = in_order(read_real_folder(Path(real_root) / folder, "left"))
    sim = load_logs(ensure_datasets(profile or config.get_profile())["pd_train"][:1], camera="left")[0]
    width = load_track("paper").line_width
    rows = []
    for name, h in heights.items():
        row = {"height": name, "height_m": h, "tape_width_m": width * h / GEOMETRY.height}
        row.update({f"speed {k} m/s": speed(run, h) for k, run in runs.items()})
        if name == "renderer":
            row[f"speed sim pd_train m/s (driven {config.SPEED_LOW:g})"] = speed(in_order(sim, real_format), h)
        rows.append(row)
    return rows


def fit_table(fits: list[dict]) -> list[dict]:
    """The fits as the notebook's table, per run: the floor corners' disparity (slope per row, the
    row where it vanishes, its value at row 300, the slant across the image as a roll), the
    vertical offset of the right lens, the tape's disparity the same way, and the height a level
    left lens needs for each slope (baseline / slope)."""
    rows = []
    for f in fits:
        t = f.get("tape", {})
        rows.append({"run": f["source"], "pairs": f["pairs"],
                     "corners_per_row": f["disparity_per_row"],
                     "corners_zero_row_px": f["disparity_zero_row"],
                     "corners_at_row_300_px": f["disparity_at_row_300_px"],
                     "corners_roll_deg": f["roll_deg"], "vertical_offset_px": f["vertical_offset_px"],
                     "tape_per_row": t.get("disparity_per_row", ""),
                     "tape_zero_row_px": t.get("disparity_zero_row", ""),
                     "tape_at_row_300_px": t.get("disparity_at_row_300_px", ""),
                     "height_from_corners_m": config.ZED_BASELINE / f["disparity_per_row"],
                     "height_from_tape_m": config.ZED_BASELINE / t["disparity_per_row"] if t else ""})
    return rows


def figure(fits: list[dict], rows: list[dict] | None = None):
    """The stereo pair on the floor (:mod:`lib.study.stereo_geometry`). Left: the disparity
    uL − uR per image row (median per band of the floor corners, middle columns; dots) with the
    corners' fit (solid) and the tape's (dashed), for the real training folders and a recorded
    set; right: the vertical offset vR − vL of the corners the same way.
    With ``rows`` (the probes), a third panel: sim-to-real MSE per probe on the real test folder
    (left lens, right lens) and the October folder. Returns the Figure."""
    import matplotlib.pyplot as plt  # heavy: only where a figure is drawn
    n = 3 if rows else 2
    fig, axes = plt.subplots(1, n, figsize=(4.6 * n, 4.0))
    colours = iter(["k", "0.45", "tab:blue", "tab:red", "tab:green"])
    v = np.linspace(180.0, 360.0, 50)
    for f in fits:
        c = next(colours)
        p = f["profile"]
        du, dv = f["disparity_coef"], f["vertical_coef"]
        label = f["source"]
        axes[0].plot(p["row"], p["disparity_px"], "o", ms=3.5, color=c)
        axes[0].plot(v, du[0] + du[1] * v + du[2] * 320.0, "-", lw=1.2, color=c,
                     label=f"{label}, floor corners")
        if "tape" in f:
            t = f["tape"]
            axes[0].plot(v, t["disparity_per_row"] * (v - t["disparity_zero_row"]), "--", lw=1.2, color=c,
                         label=f"{label}, tape")
        axes[1].plot(p["row"], p["vertical_offset_px"], "o", ms=3.5, color=c)
        axes[1].plot(v, dv[0] + dv[1] * v + dv[2] * 320.0, "-", lw=1.2, color=c, label=label)
    axes[0].set_xlabel("row in the left image (640x360 px)")
    axes[0].set_ylabel("disparity uL − uR (px)")
    axes[0].set_title("where the right lens sees the floor: across", fontsize=10)
    axes[0].legend(fontsize=6.5, loc="upper left")
    axes[1].set_xlabel("row in the left image (640x360 px)")
    axes[1].set_ylabel("vertical offset vR − vL (px)")
    axes[1].set_title("... and down", fontsize=10)
    for ax in axes[:2]:
        ax.grid(alpha=0.3)
    if rows:
        ax = axes[2]
        keys = (("test_left_mse_rad2", "test, left lens"), ("test_right_mse_rad2", "test, right lens"),
                ("october_mse_rad2", "October, left lens"))
        x = np.arange(len(rows))
        for k, (key, name) in enumerate(keys):
            ax.bar(x + (k - 1) * 0.27, [r[key] for r in rows], 0.27, label=name)
        ax.set_xticks(x, [r["probe"] for r in rows], fontsize=8)
        ax.set_ylabel("sim-to-real MSE (rad²)")
        ax.set_title("CNN-LSTM trained on the sets recorded so", fontsize=10)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return fig


def export(doc: dict, path: Path = EXPORT_PATH) -> Path:
    """Write the study ``doc`` (with the profile and the data version), atomically."""
    from lib.study.recording import data_version
    profile = config.get_profile()
    doc = {"profile": profile.name, "data_version": data_version(profile), **doc}
    return atomic_write(Path(path), json.dumps(doc, indent=1, allow_nan=False) + "\n")


def load_export(path: Path = EXPORT_PATH) -> dict:
    """The exported study at ``path``; DataError naming the file when it is missing or malformed."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise DataError(f"{path}: cannot read the stereo-geometry study ({e})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("fits"), list):
        raise DataError(f"{path}: not a stereo-geometry study (no 'fits' list)")
    return doc


def main(argv=None) -> int:
    """``python -m lib.study.stereo_study``: the fits (real folders, a recorded set), the implied
    geometry and the probes' rows, one JSON object each."""
    ap = argparse.ArgumentParser(prog="python -m lib.study.stereo_study", description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=400, help="stereo pairs per run (default 400)")
    ap.add_argument("--probes", nargs="*", default=list(PROBE_NAMES),
                    help="probes to record, train and score (default: all three; none: fits only)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0],
                    help="training seeds of every probe and of the calibrated row (default 0)")
    ap.add_argument("--export", action="store_true", help=f"write {EXPORT_PATH.name} under docs/studies")
    args = ap.parse_args(argv)
    if args.frames < 3:
        raise ConfigError(f"--frames {args.frames}: need at least 3 stereo pairs")
    for name in args.probes:
        if name not in PROBE_NAMES:
            raise ConfigError(f"unknown probe {name!r}; choose from {', '.join(PROBE_NAMES)}")
    root = config.real_data_root()
    if root is None:
        raise ConfigError("the stereo study reads the real training folders: set RACECAR_REAL_DATA")
    data = {f: folder_data(Path(root) / f, args.frames) for f in config.REAL_TRAIN_DIRS}
    fits = [fit_data(Path(f).name, *data[f]) for f in config.REAL_TRAIN_DIRS]
    pooled = real_fit(data=data)
    sim = set_stereo(frames=args.frames)
    fits += [pooled, sim]
    for f in fits:
        print(json.dumps(f), flush=True)
    specs = probe_specs(pooled, sim)
    implied = {**implied_geometry(corrected(pooled, sim)), "uncorrected": implied_geometry(pooled)}
    checks = height_checks({"floor corners": specs["height+shift"]["height_m"],   # the renderer's check
                            "tape": config.ZED_BASELINE / pooled["tape"]["disparity_per_row"]}, root)
    print(json.dumps({"implied": implied, "probes": specs, "checks": checks}), flush=True)
    rows = []
    for seed in args.seeds if args.probes else []:
        rows.append(calibrated_row(seed=seed))
        print(json.dumps(rows[-1]), flush=True)
        for name in args.probes:
            rows.append(run_probe(name, specs[name], seed=seed))
            print(json.dumps(rows[-1]), flush=True)
    if args.export:
        cmd = "python -m lib.study.stereo_study " + " ".join(argv if argv is not None else sys.argv[1:])
        print(export({"command": cmd.strip(), "fits": fits, "implied": implied, "probes": specs,
                      "checks": checks, "rows": rows}))
    return 0


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    sys.exit(_cli())

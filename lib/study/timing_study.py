"""Where the timing step's effect on sim-to-real comes from: a side study of issue 12.

The calibration ablation (:mod:`lib.study.calibration_ablation`) finds that recording the
training sets with exact 40 ms frames and a fixed PD latency, instead of the real runs' frame
intervals and the real PD's latency distribution, makes the sim-trained CNN-LSTM about twice as
good on real frames. This module measures three explanations, each as rows in the ablation's
format, scored on the real test folder (both lenses) and the October folder (left lens), with the
calibrated row of the same training seed to compare with (:func:`with_ratios`).

**1. The PD on every camera frame** (``step`` = ``async_pd_<fps>fps``). In the calibrated sets
the PD runs on the recorded frames alone (docs/DECISIONS.md "The PD as the authors ran it"), so
the label of an image is the command of the image *before* it: one recorded interval (median
43 ms) plus any latency beyond it behind the picture, against a best lag of 20 ms on the real
car. The paper says where the difference may come from: the ZED "captures 1080p HD video and
depth data at 30FPS" while "images are captured at 25 Hz from the left ZED camera using ROS".
Here the PD set is recorded with the PD on **every camera frame** at the camera's rate (``fps``,
default 30: the paper's value) and a recorder keeping the real PD run's intervals
(:mod:`lib.study.camera_rate`, :func:`lib.study.camera_rate.record_async_set`).
Only ``pd_train`` changes; the person-like sets are the calibrated ones.

**2. Which expert's sets carry it** (``step`` = ``pd:<step>, person:<step>``): ``pd_train`` from
one ablation step's recorded sets and the person-like sets from another's (e.g. the PD set with
the timing undone and the person sets calibrated), nothing recorded again.

**3. Regular or short?** (``step`` = ``person_<ms>ms``): the person-like sets recorded with
exact frames of another period than the ablation's 40 ms, e.g. the real person run's mean
interval (:func:`lib.study.camera_rate.record_fixed_period_set`), the PD set calibrated.

``python -m lib.study.timing_study [--fps 30] [--mix timing:calibrated] [--seeds 0 1]
[--calibrated] [--export]`` runs it (about 15 CPU minutes per row in the default profile) and
writes ``docs/studies/timing_study.json``, which notebook 03 shows. The recorded sets and every
model of the notebooks are unchanged: this is a measurement, not the default.
"""
from __future__ import annotations

import argparse
import json
import platform
import shutil
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from lib import cache, config
from lib.config import Profile, get_profile
from lib.control.lane import detect_line, real_to_frame
from lib.data.dataset import to_real_format
from lib.data.real import read_real_folder
from lib.data.sources import load_logs
from lib.errors import ConfigError, one_line
from lib.io import atomic_write
from lib.progress import tqdm
from lib.study import calibration_ablation as ab
from lib.study import zoo
from lib.study.camera_rate import (ZED_FPS, camera_substeps, period_substeps, record_async_set,
                                   record_fixed_period_set)
from lib.study.detector_view import MAX_STEP_S as JITTER_MAX_STEP_S, robust_sd
from lib.study.recording import RECORDING_CODE, data_version, ensure_datasets, record_specs

EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "timing_study.json"
"""Where ``--export`` writes the study's rows."""
CODE = (*RECORDING_CODE, "study/camera_rate.py")
"""Parts of lib whose change makes the study's recorded set stale."""
MAX_PERSON_FRAMES = 100_000
"""The most images ``--person-frames`` asks per person-like set."""


def _recorded_sets(profile: Profile, dirname: str, names: tuple[str, ...], record,
                   tag: dict) -> dict[str, list[Path]]:
    """The calibrated sets (:func:`lib.study.recording.ensure_datasets`) with the sets ``names``
    recorded by ``record(spec, folder)`` instead, under ``data/<profile>/ablation/<dirname>/``
    (own manifest, tagged with ``tag``, the specs and the code; recorded if missing or stale)."""
    specs = [s for s in record_specs(profile) if s.name in names]
    root = config.data_dir() / profile.name / "ablation" / dirname
    want = {"code": cache.code_version(CODE), "specs": [asdict(s) for s in specs], **tag}
    manifest = cache.JsonCache(root / "manifest.json", tag=want)
    have = manifest.entries()
    sets = dict(ensure_datasets(profile))
    if have and all(n in have for n in names) and all(
            (root / p).exists() for n in names for p in have[n]):
        sets.update({n: [root / p for p in have[n]] for n in names})
        return sets
    if root.exists():
        shutil.rmtree(root)
    mine = {s.name: record(s, root / s.name) for s in specs}
    manifest.replace({n: [str(p.relative_to(root)) for p in bags] for n, bags in mine.items()})
    sets.update(mine)
    return sets


def async_sets(profile: Profile | None = None, fps: float = ZED_FPS) -> dict[str, list[Path]]:
    """The enriched training sets with ``pd_train`` recorded at the camera rate (the person-like
    sets are the calibrated ones), under ``data/<profile>/ablation/async_pd_<fps>fps/``."""
    return _recorded_sets(profile or get_profile(), f"async_pd_{fps:g}fps", ("pd_train",),
                          lambda spec, folder: record_async_set(spec, folder, fps),
                          {"fps": fps, "substeps": list(camera_substeps(fps))})


def _period_name(period_ms: float, frames: int | None) -> str:
    """A fixed-period row's step and folder name: ``person_<ms>ms`` (``_<frames>f`` with a
    frame count other than the profile's)."""
    return f"person_{period_ms:g}ms" + (f"_{frames}f" if frames is not None else "")


def check_person_frames(frames: int | None) -> int | None:
    """``frames`` if it is None or 1..MAX_PERSON_FRAMES, else a ConfigError."""
    if frames is not None and not 1 <= frames <= MAX_PERSON_FRAMES:
        raise ConfigError(f"person-like sets of {frames!r} frames: expected 1-{MAX_PERSON_FRAMES}")
    return frames


def person_period_sets(profile: Profile | None = None, period_ms: float = 45.0,
                       frames: int | None = None) -> dict[str, list[Path]]:
    """The enriched training sets with the person-like sets recorded with exact ``period_ms``
    frames (:func:`lib.study.camera_rate.record_fixed_period_set`; the PD set is the calibrated
    one), under ``data/<profile>/ablation/<name>/`` (:func:`_period_name`). ``frames``: images
    per person-like set in place of the profile's (None: the profile's), e.g. to cover the same
    stretch of track as another period: 900 frames of 40 ms take as long as 800 of 45 ms."""
    check_person_frames(frames)

    def record(spec, folder):
        spec = spec if frames is None else replace(spec, frames=frames)
        return record_fixed_period_set(spec, folder, period_ms)
    return _recorded_sets(profile or get_profile(), _period_name(period_ms, frames),
                          ("human_ccw", "human_cw"), record,
                          {"period_ms": period_ms, **({"frames": frames} if frames else {})})


def row_checkpoint(profile: Profile, name: str | None, seed: int) -> Path:
    """Where a row's CNN-LSTM is kept, beside the ablation's (``name`` None: the calibrated sets,
    at the profile's seed ``cnn_lstm_sim`` itself)."""
    if name is None and seed == profile.seed:
        return zoo.checkpoint_path(ab.BASE_RECIPE, profile)
    tag = "" if seed == profile.seed else f"-seed{seed}"
    return (config.runs_dir() / profile.name / f"sim-{data_version(profile)}" / "ablation"
            / (ab.BASE_RECIPE + (f"-{name}" if name else "") + f"{tag}.pt"))


def study_row(step: str, undone: str, make_sets, name: str | None, profile: Profile | None,
              real_root: Path | None, progress: bool, seed: int | None, transform=None) -> dict:
    """One row: ``make_sets(profile)`` -> {set: bags}, the CNN-LSTM trained (or read back) at
    :func:`row_checkpoint` (``name``: the row's own checkpoint; None: the calibrated row's) and
    scored (:func:`lib.study.calibration_ablation.train_and_score`; ``transform`` of the loaded
    training logs as there)."""
    profile = profile or get_profile()
    root = real_root or config.real_data_root()
    if root is None:
        raise ConfigError("the timing study scores on the real data: set RACECAR_REAL_DATA")
    seed = profile.seed if seed is None else int(seed)
    t0, c0 = time.perf_counter(), time.process_time()
    row = ab.train_and_score(make_sets(profile), row_checkpoint(profile, name, seed), Path(root),
                             profile, progress, seed, transform)
    return {"step": step, "seed": seed, "undone": undone, **row,
            "cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - t0}


def run_async(profile: Profile | None = None, fps: float = ZED_FPS, real_root: Path | None = None,
              progress: bool = True, seed: int | None = None) -> dict:
    """Record (or reuse) the camera-rate PD set, train the CNN-LSTM and score it: one row in the
    calibration ablation's format (``step`` = ``async_pd_<fps>fps``, ``seed`` = the training's
    seed; None: the profile's, the recorded sets are the same for every training seed)."""
    name = f"async_pd_{fps:g}fps"
    return study_row(name, f"none; the PD on every camera frame at {fps:g} FPS, the recorder "
                           "keeping the real intervals", lambda p: async_sets(p, fps), name, profile,
                     real_root, progress, seed)


def run_person_period(profile: Profile | None = None, period_ms: float = 45.0,
                      real_root: Path | None = None, progress: bool = True,
                      seed: int | None = None, frames: int | None = None) -> dict:
    """The person-like sets recorded with exact ``period_ms`` frames (``frames`` per set, None:
    the profile's), the PD set calibrated: trained and scored as every row (``step`` =
    :func:`_period_name`)."""
    name = _period_name(period_ms, frames)
    count = "" if frames is None else f", {frames} per set"
    return study_row(name, f"the person sets with exact {period_ms:g} ms frames{count}, the PD set "
                      "calibrated", lambda p: person_period_sets(p, period_ms, frames), name,
                profile, real_root, progress, seed)


def calibrated_row(profile: Profile | None = None, real_root: Path | None = None,
                   progress: bool = True, seed: int | None = None) -> dict:
    """The calibrated sets' row at training ``seed``, to compare with: the profile's seed is
    ``cnn_lstm_sim`` itself (notebook 03's model 2, read back), another seed is trained beside
    the ablation's checkpoints."""
    return study_row("calibrated", "none; the PD on the recorded frames (the calibrated sets)",
                ensure_datasets, None, profile, real_root, progress, seed)


def detector_jitter(images, stamps_s, real: bool) -> dict:
    """How much the authors' detector's error e (px) moves from one frame to the next.

    ``images``: (N, H, W, 3) uint8 frames of one run in time order, the real 224x224 format
    (``real``) or the simulator's 640x360, which first goes through the real crop and squash
    (:func:`lib.data.dataset.to_real_format`) so that both reach the detector alike
    (:func:`lib.control.lane.real_to_frame`). Over consecutive frames at most
    :data:`JITTER_MAX_STEP_S` apart with the line found: ``mean_abs_step_px`` (mean |e_k -
    e_(k-1)|) and ``robust_sd_d2_px`` (1.4826 x the median absolute deviation of the second
    difference e_k - (e_(k-1) + e_(k+1)) / 2: frame-to-frame jitter, little of the car's smooth
    motion, none of the detector's rare jumps)."""

    dets = [detect_line(real_to_frame(im if real else to_real_format(im))) for im in images]
    e = np.array([d.error_px for d in dets], float)
    found = np.array([d.found for d in dets], bool)
    dt = np.diff(np.asarray(stamps_s, float))
    step_ok = found[1:] & found[:-1] & (dt <= JITTER_MAX_STEP_S)
    d2_ok = step_ok[1:] & step_ok[:-1]
    d2 = (e[1:-1] - (e[:-2] + e[2:]) / 2)[d2_ok]
    steps = np.abs(np.diff(e))[step_ok]
    return {"frames": int(len(e)), "found_%": float(100 * found.mean()) if len(e) else 0.0,
            "mean_abs_step_px": float(steps.mean()) if len(steps) else float("nan"),
            "robust_sd_d2_px": robust_sd(d2)}


def jitter_rows(profile: Profile | None = None, real_root: Path | None = None,
                fps: float = ZED_FPS) -> list[dict]:
    """:func:`detector_jitter` (left lens) of the two real training runs (the PD's and the
    person's), the calibrated simulated ``pd_train`` and ``human_ccw``, and the camera-rate
    ``pd_train`` at ``fps``: one row each, pooled frame-weighted over a set's runs."""

    profile = profile or get_profile()
    root = real_root or config.real_data_root()
    if root is None:
        raise ConfigError("the timing study scores on the real data: set RACECAR_REAL_DATA")
    groups = []
    for name, folder in zip(("real PD run", "real person run"), config.REAL_TRAIN_DIRS):
        log = read_real_folder(Path(root) / folder, "left")
        groups.append((name, [detector_jitter(log.images, log.stamps_ns / 1e9, True)]))
    sets = ensure_datasets(profile)
    for name, paths in (("sim pd_train (PD on the recorded frames)", sets["pd_train"]),
                        ("sim human_ccw", sets["human_ccw"]),
                        (f"sim pd_train (PD on every camera frame, {fps:g} FPS)",
                         async_sets(profile, fps)["pd_train"])):
        groups.append((name, [detector_jitter(lg.images, lg.stamps_ns / 1e9, False)
                              for lg in load_logs(paths, "left")]))
    rows = []
    for name, per in groups:
        n = np.array([p["frames"] for p in per], float)
        rows.append({"frames": name, "n": int(n.sum()),
                     **{k: float(np.average([p[k] for p in per], weights=n))
                        for k in ("found_%", "mean_abs_step_px", "robust_sd_d2_px")}})
    return rows


def check_mix(text: str) -> tuple[str, str]:
    """``"<pd step>:<person step>"`` -> (pd step, person step), each an ablation step."""
    parts = text.split(":")
    if len(parts) != 2:
        raise ConfigError(f"--mix {text!r}: expected PD_STEP:PERSON_STEP, e.g. timing:calibrated")
    ab.check_steps(parts)
    return parts[0], parts[1]


def mixed_row(pd_from: str, person_from: str, profile: Profile | None = None,
              real_root: Path | None = None, progress: bool = True, seed: int | None = None) -> dict:
    """``pd_train`` from ablation step ``pd_from``'s sets, the person-like sets from
    ``person_from``'s (:func:`lib.study.calibration_ablation.step_sets`, recorded if missing):
    trained and scored as every row."""
    ab.check_steps([pd_from, person_from])

    def make_sets(p):
        sets = dict(ab.step_sets(person_from, p))
        sets["pd_train"] = ab.step_sets(pd_from, p)["pd_train"]
        return sets
    return study_row(f"pd:{pd_from}, person:{person_from}",
                f"the PD set of the {pd_from} row, the person sets of the {person_from} row",
                make_sets, f"pd_{pd_from}-person_{person_from}", profile, real_root, progress, seed)


def with_ratios(rows: list[dict]) -> list[dict]:
    """``rows`` with each row's MSE over the calibrated row's of the same training seed
    (``test_vs_calibrated``, ``october_vs_calibrated``; < 1: the row is better on real frames)."""
    ref = {r["seed"]: r for r in rows if r["step"] == "calibrated"}
    for r in rows:
        if r["seed"] in ref:
            r["test_vs_calibrated"] = r["test_mse_rad2"] / ref[r["seed"]]["test_mse_rad2"]
            r["october_vs_calibrated"] = r["october_mse_rad2"] / ref[r["seed"]]["october_mse_rad2"]
    return rows


def _short_label(step: str) -> str:
    """A row's step as a two-line axis label."""
    if step == "calibrated":
        return "calibrated\n"
    if step.startswith("async_pd_"):
        return "PD every frame\n" + step[len("async_pd_"):].replace("fps", " FPS")
    if step.startswith("real_format_"):
        return "frames as the real\nfiles: " + step[len("real_format_"):]
    if step.startswith("person_"):
        period, _, frames = step[len("person_"):].partition("_")
        return "person sets:\nexact " + period.replace("ms", " ms") + (
            f", {frames[:-1]} fr." if frames else "")
    if ", " not in step:
        return step + "\n"
    pd, person = (part.split(":", 1)[1] for part in step.split(", "))
    return f"PD set: {pd}\nperson: {person}"


def study_figure(rows: list[dict], constant_mse: float | None = None):
    """Bars of each row's real test-folder and October MSE (rad²), labelled with its step and
    training seed, the constant predictor's test MSE as a line; returns the figure."""
    import matplotlib.pyplot as plt
    labels = [f"{_short_label(r['step'])}\nseed {r['seed']}" for r in rows]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(8.0, 1.1 * len(rows)), 3.8))
    ax.bar(x - 0.2, [r["test_mse_rad2"] for r in rows], 0.4, label="real test folder (both lenses)")
    ax.bar(x + 0.2, [r["october_mse_rad2"] for r in rows], 0.4, label="October folder (left lens)")
    if constant_mse is not None:
        ax.axhline(constant_mse, color="k", ls="--", lw=1, label="constant predictor, test folder")
    ax.set_xticks(x, labels, fontsize=7.5)
    ax.set_ylabel("MSE on real frames, rad²")
    ax.set_title("Sim-trained CNN-LSTM on real frames: where the timing step's effect comes from",
                 fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def merged_rows(path: Path, rows: list[dict],
                command: str = "python -m lib.study.timing_study --export") -> list[dict]:
    """The rows of the study file at ``path`` (written by ``command``; none if it is missing)
    whose (step, seed) is not among ``rows``, then ``rows``; grouped by step (in the order the
    steps first appear), each step's rows by seed."""
    if not Path(path).exists():
        return list(rows)
    new = {(r["step"], r["seed"]) for r in rows}
    old = ab.recorded_rows(Path(path), command)["rows"]
    merged = [r for r in old if (r["step"], r.get("seed")) not in new] + list(rows)
    first = {}
    for r in merged:
        first.setdefault(r["step"], len(first))
    return sorted(merged, key=lambda r: (first[r["step"]], r.get("seed", 0)))


def export(rows: list[dict], profile: Profile, path: Path = EXPORT_PATH,
           jitter: list[dict] | None = None) -> Path:
    """Write ``rows`` (and the detector-jitter rows, :func:`jitter_rows`) with how they were
    made to ``path`` (JSON, atomically)."""
    doc = {"study": "where the timing step's effect comes from (lib.study.timing_study)",
           "command": "python -m lib.study.timing_study --export", "profile": profile.name,
           "data_version": data_version(profile), "code_version": cache.code_version(CODE),
           "python": platform.python_version(), "rows": rows, "detector_jitter": jitter or []}
    atomic_write(Path(path), json.dumps(doc, indent=1) + "\n")
    return Path(path)


def add_row_arguments(parser, export_path: Path) -> None:
    """The options every study in the ablation's row format takes: ``--seeds``, ``--calibrated``,
    ``--profile``, ``--export [FILE]`` (default ``export_path``) and ``--append``."""
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="training seeds (default: the profile's)")
    parser.add_argument("--calibrated", action="store_true",
                        help="also the calibrated sets' row at each seed (to compare with)")
    parser.add_argument("--profile", default=None, help="profile (default: RACECAR_PROFILE)")
    parser.add_argument("--export", nargs="?", const=str(export_path), default=None, metavar="FILE",
                        help=f"write the rows to FILE (default docs/studies/{Path(export_path).name})")
    parser.add_argument("--append", action="store_true",
                        help="with --export: keep FILE's rows of other steps or seeds, replace the rest")


def main(argv=None) -> int:
    """The study's command line: one JSON line per row."""
    p = argparse.ArgumentParser(prog="python -m lib.study.timing_study", description=__doc__.split("\n")[0])
    p.add_argument("--fps", type=float, nargs="*", default=[ZED_FPS],
                   help=f"camera rates of the camera-rate PD rows (default {ZED_FPS:g}, the paper's; "
                        "none: no such row)")
    p.add_argument("--mix", nargs="*", default=[], metavar="PD_STEP:PERSON_STEP",
                   help="rows with the PD set of one ablation step and the person sets of another")
    p.add_argument("--person-period-ms", type=float, nargs="*", default=[], metavar="MS",
                   help="rows with the person sets recorded with exact MS-ms frames")
    p.add_argument("--person-frames", type=int, default=None, metavar="N",
                   help="with --person-period-ms: N images per person-like set (default: the "
                        "profile's)")
    add_row_arguments(p, EXPORT_PATH)
    args = p.parse_args(argv)
    profile = get_profile(args.profile)
    for fps in args.fps:
        camera_substeps(fps)                  # bad arguments fail before any work
    for ms in args.person_period_ms:
        period_substeps(ms)
    if args.person_frames is not None:
        if not args.person_period_ms:
            raise ConfigError("--person-frames: give the rows' periods with --person-period-ms")
        check_person_frames(args.person_frames)
    mixes = [check_mix(m) for m in args.mix]
    rows, seeds = [], args.seeds or [profile.seed]
    runs = ([("calibrated", None, seed) for seed in seeds] if args.calibrated else []) + [
        ("fps", fps, seed) for fps in args.fps for seed in seeds] + [
        ("mix", mix, seed) for mix in mixes for seed in seeds] + [
        ("period", ms, seed) for ms in args.person_period_ms for seed in seeds]
    if not runs:
        raise ConfigError("nothing to run: give --fps, --mix, --person-period-ms or --calibrated")
    for kind, what, seed in tqdm(runs, desc="timing study"):
        rows.append(calibrated_row(profile, seed=seed) if kind == "calibrated" else
                    run_async(profile, what, seed=seed) if kind == "fps" else
                    run_person_period(profile, what, seed=seed, frames=args.person_frames)
                    if kind == "period" else
                    mixed_row(*what, profile, seed=seed))
        print(json.dumps(rows[-1], default=str), flush=True)
    if args.append and args.export is not None:
        rows = merged_rows(Path(args.export), rows)
    rows = with_ratios(rows)
    if args.export is not None:
        jitter = jitter_rows(profile)
        for row in jitter:
            print(json.dumps(row), flush=True)
        print(export(rows, profile, Path(args.export), jitter))
    return 0


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    sys.exit(_cli())

__all__ = ["EXPORT_PATH", "async_sets", "calibrated_row", "check_mix", "detector_jitter", "export",
           "check_person_frames", "study_row", "add_row_arguments", "jitter_rows", "merged_rows", "mixed_row", "person_period_sets", "run_async", "run_person_period",
           "study_figure", "with_ratios"]

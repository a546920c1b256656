"""What the sim-trained CNN-LSTM reads on real frames: the colours' saturation (a side study of
issue 12's sim-to-real figure of merit).

The calibration made the simulated tape's colours those of the real tape (median saturation per
lens within a few levels, :mod:`lib.sim.calib`), yet ``cnn_lstm_sim`` reads the real frames much
worse than the simulated ones, most of all on the right lens. Three measurements:

- :func:`dose_rows` — a diagnosis, no training: the model's MSE on real and simulated frames
  whose colours were made more or less saturated (:func:`saturate`, the blend with the frame's
  own grey that ``ColorJitter(saturation=...)`` of torchvision applies). If the model reads the
  real tape too weakly, more saturated real frames score better; the simulated frames are the
  control.
- :func:`run_probe` — the same recipe trained on the calibrated sets with every training frame's
  saturation drawn per frame from ``SAT_RANGE`` (the common ``ColorJitter(saturation=0.5)``
  range, chosen before any score was seen, not tuned), scored on the real test folder (both
  lenses and each), the October folder, and the two real training folders (which no model here
  trains on: the only real frames a choice between recipes may look at).
- :func:`direction_row` — where the predictions' lean comes from: the published person run
  drives counter-clockwise only, as the PD run does, while the simulated enriched sets hold a
  clockwise person-like set, so their mean label is far below every real folder's. The same
  recipe trained with that set replaced by a second counter-clockwise one (the clockwise set's
  start and seeds, the other way round; its frames and everything else as before), scored as
  :func:`run_probe` scores.

``python -m lib.study.tape_salience [--parts dose probe direction] [--factors 0.5 1.5 2 3]
[--seeds 0 1] [--export]`` prints one JSON object per row (``--export`` writes
``docs/studies/tape_salience.json``, keeping the parts not run from the file). Probes retrain a
CNN-LSTM (about 6 min each on 2 cores).
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from lib import config
from lib.errors import ConfigError, DataError, one_line
from lib.io import atomic_write

EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "tape_salience.json"
"""Where ``--export`` writes the study."""
FACTORS = (0.5, 1.5, 2.0, 3.0)
"""Saturation factors of the diagnosis (1 = the frames as they are, always scored)."""
SAT_RANGE = (0.5, 1.5)
"""Per-frame saturation factors of the probe's training frames, drawn uniformly."""
PARTS = ("dose", "probe", "direction")
"""What the command line can run."""
PROBE = "saturation jitter"
"""The probe's name (its checkpoint: ``cnn_lstm_sim-satjitter[-seedK].pt`` beside the ablation's)."""


def saturate(img: np.ndarray, factor: float) -> np.ndarray:
    """(H, W, 3) uint8 BGR with its saturation scaled by ``factor``: the blend
    ``factor * img + (1 - factor) * grey(img)``, saturated to 0..255 (1 = unchanged)."""
    if not np.isfinite(factor) or factor < 0:
        raise ConfigError(f"saturation factor {factor!r} must be finite and >= 0")
    grey = cv2.cvtColor(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    return cv2.addWeighted(img, float(factor), grey, 1.0 - float(factor), 0.0)


def saturated_log(log, factor):
    """``log`` (a DriveLog) with every image through :func:`saturate`; ``factor`` a number or a
    (N,) array of one factor per image."""
    f = np.broadcast_to(np.asarray(factor, np.float64), (len(log),))
    return replace(log, images=np.stack([saturate(im, k) for im, k in zip(log.images, f)]))


def jitter_logs(logs: list, seed: int, lo_hi: tuple = SAT_RANGE) -> list:
    """The probe's training transform: each image of ``logs`` at a saturation factor drawn
    uniformly from ``lo_hi``, per image, from ``make_rng(seed, "saturation-jitter", log index)``."""
    out = []
    for i, log in enumerate(logs):
        rng = config.make_rng(seed, "saturation-jitter", i)
        out.append(saturated_log(log, rng.uniform(lo_hi[0], lo_hi[1], len(log))))
    return out


def _score(ckpt: Path, log, camera: str) -> dict:
    """MSE, bias (mean prediction - label) and correlation of ``ckpt`` on one log."""
    from lib.study.protocol import predict_checkpoint
    r = predict_checkpoint(ckpt, [log], camera)
    e = r["pred"] - r["true"]
    return {"mse_rad2": float(r["mse"]), "bias_rad": float(e.mean()),
            "corr": float(np.corrcoef(r["pred"], r["true"])[0, 1]), "n": int(len(e))}


def scored_logs(root: Path, sim_sets: dict | None = None) -> list[tuple[str, str, object]]:
    """(data name, lens, DriveLog) of what the diagnosis scores: the real test folder (each
    lens), the October folder (left), the two real training folders (each lens) and, when given,
    the first bag of the recorded ``pd_test`` (each lens; ``sim_sets``: {set: bags})."""
    from lib.data.sources import load_logs
    from lib.study.protocol import real_paths
    paths = real_paths(root)
    items = [("real test", paths["test"], ("left", "right")),
             ("real October", paths["crossday"], ("left",))]
    items += [(f"real train {Path(p).name}", p, ("left", "right")) for p in paths["train"]]
    if sim_sets is not None:
        items.append(("sim pd_test", sim_sets["pd_test"][0], ("left", "right")))
    return [(name, lens, load_logs([path], lens)[0]) for name, path, lenses in items for lens in lenses]


def dose_rows(ckpt: Path, logs: list, factors=FACTORS) -> list[dict]:
    """Per scored log (:func:`scored_logs`) and saturation factor (1 and ``factors``): the
    model's score on the log's frames at that saturation."""
    rows = []
    for name, lens, log in logs:
        for f in sorted({1.0, *map(float, factors)}):
            rows.append({"data": name, "lens": lens, "factor": f,
                         **_score(ckpt, log if f == 1.0 else saturated_log(log, f), lens)})
    return rows


def probe_checkpoint(profile, seed: int) -> Path:
    """Where the probe's CNN-LSTM at training ``seed`` is kept (beside the ablation's)."""
    from lib.study.timing_study import row_checkpoint
    return row_checkpoint(profile, "satjitter", seed)


def run_probe(seed: int, profile=None, root: Path | None = None, progress: bool = True) -> dict:
    """The calibration ablation's CNN-LSTM trained (or read back) on the calibrated sets with
    :func:`jitter_logs` at training ``seed`` -> one row: the ablation's columns plus each lens of
    the real test folder and the two real training folders' MSE."""
    from lib.study import calibration_ablation as ab
    from lib.study.recording import ensure_datasets
    from lib.study.stereo_study import lens_scores
    profile = profile or config.get_profile()
    root = Path(root or _root())
    ckpt = probe_checkpoint(profile, seed)
    row = ab.train_and_score(ensure_datasets(profile), ckpt, root, profile, progress, seed,
                             transform=lambda logs: jitter_logs(logs, seed))
    return {"probe": PROBE, "seed": seed, "sat_range": list(SAT_RANGE), **row,
            **lens_scores(ckpt, root, profile), **train_scores(ckpt, root)}


def calibrated_row(seed: int, profile=None, root: Path | None = None, progress: bool = True) -> dict:
    """The calibrated sets' row at training ``seed`` scored as :func:`run_probe` scores."""
    from lib.study import timing_study as ts
    from lib.study.recording import ensure_datasets
    from lib.study.stereo_study import lens_scores
    profile = profile or config.get_profile()
    root = Path(root or _root())
    row = ts.calibrated_row(profile, root, progress, seed)
    ckpt = ts.row_checkpoint(profile, None, seed)
    return {"probe": "calibrated", "train_label_mean_rad": train_label_mean(ensure_datasets(profile)),
            **row, **lens_scores(ckpt, root, profile), **train_scores(ckpt, root)}


def train_label_mean(sets: dict) -> float:
    """Mean label (saturated to the steering limit, rad) of the recipe's training sets in ``sets``."""
    from lib.data.sources import load_logs
    from lib.study.calibration_ablation import TRAIN_SETS
    return float(np.mean(np.concatenate([np.clip(g.steering, -config.STEER_LIMIT, config.STEER_LIMIT)
                                         for n in TRAIN_SETS for g in load_logs(sets[n], "left")])))


def train_scores(ckpt: Path, root: Path) -> dict:
    """MSE of ``ckpt`` on each lens of the two real training folders and their mean, rad²."""
    from lib.study.protocol import evaluate_cached, real_paths
    out = {}
    for path in real_paths(root)["train"]:
        for lens in ("left", "right"):
            r = evaluate_cached(ckpt, [path], f"train-{lens}", lens)
            out[f"train {Path(path).name} {lens}"] = float(r["mse"])
    return {"real_train_mse_rad2": out, "real_train_mean_mse_rad2": float(np.mean(list(out.values())))}


DIRECTION = "person sets one way"
"""The direction probe's name (its checkpoint: ``cnn_lstm_sim-ccwonly[-seedK].pt``)."""


def ccw_person_set(profile=None) -> list[Path]:
    """The second counter-clockwise person-like set (the ``human_cw`` spec driven the other way
    round) under ``data/<profile>/salience_probe/``, recorded once per data version (a
    ``spec.json`` beside the bags names the spec and the data version they were recorded with; a
    half-recorded set is never kept under its name)."""
    import shutil
    from dataclasses import asdict
    from lib.study.recording import data_version, record_set, record_specs
    profile = profile or config.get_profile()
    cw = next(s for s in record_specs(profile) if s.name == "human_cw")
    spec = replace(cw, name="human_ccw_b", direction="ccw")
    folder = config.data_dir() / profile.name / "salience_probe" / spec.name
    want = json.dumps({"spec": asdict(spec), "data_version": data_version(profile)}, sort_keys=True)
    stamp = folder / "spec.json"
    if not (stamp.exists() and stamp.read_text() == want):
        tmp = folder.with_name(folder.name + ".partial")
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(folder, ignore_errors=True)
        record_set(spec, tmp)
        (tmp / "spec.json").write_text(want)
        tmp.rename(folder)
    return sorted(p for p in folder.iterdir() if p.is_dir())


def direction_row(seed: int, profile=None, root: Path | None = None, progress: bool = True) -> dict:
    """The recipe trained (or read back) on ``pd_train``, ``human_ccw`` and :func:`ccw_person_set`
    in place of ``human_cw`` at training ``seed``, scored as :func:`run_probe` scores, with the
    pooled training labels' mean (saturated, rad)."""
    from lib.study import calibration_ablation as ab
    from lib.study.recording import ensure_datasets
    from lib.study.stereo_study import lens_scores
    from lib.study.timing_study import row_checkpoint
    profile = profile or config.get_profile()
    root = Path(root or _root())
    sets = {**ensure_datasets(profile), "human_cw": ccw_person_set(profile)}
    ckpt = row_checkpoint(profile, "ccwonly", seed)
    row = ab.train_and_score(sets, ckpt, root, profile, progress, seed)
    return {"probe": DIRECTION, "seed": seed, "train_label_mean_rad": train_label_mean(sets), **row,
            **lens_scores(ckpt, root, profile), **train_scores(ckpt, root)}


def load_export(path: Path = EXPORT_PATH) -> dict:
    """The exported study at ``path`` (DataError naming the file when missing or malformed)."""
    from lib.study.calibration_ablation import recorded_rows
    doc = recorded_rows(path, "python -m lib.study.tape_salience --export", keys=("probe", "test_mse_rad2"))
    if not doc.get("dose") or any(k not in r for r in doc["dose"] for k in ("data", "lens", "factor", "mse_rad2")):
        raise DataError(f"{path}: malformed dose rows")
    return doc


def dose_table(dose: list[dict]) -> list[dict]:
    """One row per (data, lens): the MSE at each saturation factor and its ratio at the largest
    factor to the frames as they are."""
    out = {}
    for r in dose:
        row = out.setdefault((r["data"], r["lens"]), {"data": _short(r["data"]), "lens": r["lens"]})
        row[f"mse_rad2 at x{r['factor']:g}"] = r["mse_rad2"]
    for row in out.values():
        top = max(float(k.split(" x")[1]) for k in row if k.startswith("mse_rad2"))
        row[f"x{top:g} / x1"] = row[f"mse_rad2 at x{top:g}"] / row["mse_rad2 at x1"]
    return list(out.values())


def probe_table(rows: list[dict]) -> list[dict]:
    """The probe and calibrated rows, the columns worth a table (MSE rad², mean label rad)."""
    keys = ("probe", "seed", "test_mse_rad2", "test_left_mse_rad2", "test_right_mse_rad2",
            "october_mse_rad2", "real_train_mean_mse_rad2", "val_mse_rad2 (sim)", "train_label_mean_rad")
    return [{k: r.get(k, "") for k in keys} for r in rows]


def _short(data: str) -> str:
    """A data set's name for a legend (the real training folders as the runs they hold)."""
    for folder, run in zip(config.REAL_TRAIN_DIRS, ("real PD run (train)", "real person run (train)")):
        if data == f"real train {Path(folder).name}":
            return run
    return data


def dose_figure(dose: list[dict]):
    """MSE (rad², log scale) against the saturation factor: one colour per data set, the left
    lens solid and the right lens dotted (the simulated test run in grey)."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8.5, 4.2))
    groups, colours = {}, {}
    for r in dose:
        groups.setdefault((r["data"], r["lens"]), []).append((r["factor"], r["mse_rad2"]))
    for (data, lens), pts in groups.items():
        f, m = zip(*sorted(pts))
        if data not in colours:
            colours[data] = "0.45" if data.startswith("sim") else f"C{len(colours)}"
        ax.plot(f, m, "-" if lens == "left" else ":", marker="o", ms=3, color=colours[data],
                label=f"{_short(data)}, {lens}")
    ax.axvline(1.0, color="0.6", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("saturation factor of the frames (1 = as recorded)")
    ax.set_ylabel("MSE of cnn_lstm_sim, rad²")
    ax.set_title("The sim-trained CNN-LSTM on frames made paler or more saturated")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    return fig


def _root() -> Path:
    from lib.study.protocol import require_real_root
    return require_real_root("the tape salience study")


def export(doc: dict, path: Path = EXPORT_PATH) -> Path:
    """Write the study (with its profile and data version) to ``path`` atomically."""
    from lib.study.recording import data_version
    profile = config.get_profile()
    doc = {"profile": profile.name, "data_version": data_version(profile), **doc}
    atomic_write(Path(path), (json.dumps(doc, indent=1) + "\n").encode())
    return Path(path)


def main(argv=None) -> int:
    """``python -m lib.study.tape_salience``: the diagnosis on ``cnn_lstm_sim``, the probes' rows,
    one JSON object each."""
    ap = argparse.ArgumentParser(prog="python -m lib.study.tape_salience", description=__doc__.split("\n")[0])
    ap.add_argument("--parts", nargs="+", default=list(PARTS), choices=PARTS,
                    help="what to run (default all): the diagnosis, the saturation probe, the direction probe")
    ap.add_argument("--factors", type=float, nargs="*", default=list(FACTORS),
                    help="saturation factors of the diagnosis besides 1 (default 0.5 1.5 2 3)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1],
                    help="training seeds of the probes and the calibrated rows (default 0 1)")
    ap.add_argument("--export", action="store_true",
                    help=f"write {EXPORT_PATH.name} under docs/studies (the parts not run kept from it)")
    args = ap.parse_args(argv)
    for f in args.factors:
        if not (np.isfinite(f) and 0 <= f <= 10):
            raise ConfigError(f"--factors {f!r}: a saturation factor must be within 0..10")
    from lib.study.recording import ensure_datasets
    from lib.study.timing_study import row_checkpoint
    profile, root = config.get_profile(), _root()
    old = load_export(EXPORT_PATH) if args.export and EXPORT_PATH.exists() else {"dose": [], "rows": []}
    dose, rows = old["dose"], list(old["rows"])
    cal = {}   # seed -> the calibrated row (trains cnn_lstm_sim when it is missing)
    if "dose" in args.parts:
        cal[profile.seed] = calibrated_row(profile.seed, profile, root)
        dose = dose_rows(row_checkpoint(profile, None, profile.seed),
                         scored_logs(root, ensure_datasets(profile)), args.factors)
        for r in dose:
            print(json.dumps(r), flush=True)
    runs = {"probe": run_probe, "direction": direction_row}
    for seed in args.seeds:
        new = [cal.get(seed) or calibrated_row(seed, profile, root)]
        new += [runs[part](seed, profile, root) for part in PARTS[1:] if part in args.parts]
        for r in new:
            rows = [x for x in rows if (x["probe"], x["seed"]) != (r["probe"], r["seed"])] + [r]
            print(json.dumps(r), flush=True)
    if args.export:
        cmds = [old["command"]] if "command" in old else []
        cmd = "python -m lib.study.tape_salience " + " ".join(argv if argv is not None else sys.argv[1:])
        order = {p: k for k, p in enumerate(("calibrated", PROBE, DIRECTION))}
        rows.sort(key=lambda r: (r["seed"], order.get(r["probe"], 9)))
        print(export({"command": "; ".join(cmds + [cmd.strip()]), "model": "cnn_lstm_sim",
                      "dose": dose, "rows": rows}, EXPORT_PATH))
    return 0


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    sys.exit(_cli())

"""Does the tape's brightness follow the floor's? (a side study of issue 12's appearance calibration).

The far-fade study (:mod:`lib.study.tape_fade`) left one difference of the tape's colour
unexplained: measured on its connected pixels, the real tape's brightness spreads about twice as
wide over the frames as the rendered tape's. This study asks where that spread comes from. Per
224x224 crop it takes the median V of the floor (crop rows :data:`lib.study.floor_light.FLOOR_ROWS`, off the tape) and
of the tape's connected pixels (:func:`lib.study.calibration_features.connected_tape`) in a near
and a mid band (:data:`BANDS`), and over the frames of a run (:func:`follow_stats`):

- how closely the tape's brightness follows the floor's (slope and correlation of tape V on
  floor V) and how widely each spreads;
- how slowly the floor's brightness changes (the share of its variance at periods over 5 s, on
  a 0.1 s grid of the stamps).

Rows (:func:`run`): the two real training folders (the runs the calibration may use), the
recorded ``pd_train`` sets (the calibrated sheen, and the far-fade study's refitted sheen on the
paper track and on the reconstructed track with the trim), and a render probe of the refitted
sheen with and without the tape mirroring the floor beneath it (:func:`mirrored`: the tape's
colour moves by ``beta`` times the floor's grey deviation under it, what a glossy tape showing
the floor's own reflections would do).

Then a probe of a frame-wide light (:func:`room_light`): a smooth world-fixed light field of
:data:`LIGHT_SCALE_M` multiplying the floor and the tape alike, with the floor's own soft
reflections scaled down. A grid of candidates (:data:`AMPLITUDES` x :data:`GLOSS_FACTORS`,
:func:`light_rows`) drives the probes' short PD sets; each is scored against the real training
folders' statistics (:data:`MATCH_SCALES`, :func:`match_score`), never against the labels, which
are recorded beside. With ``--seeds`` the best candidate's four sets are recorded
(:func:`light_sets`) and the calibration ablation's CNN-LSTM is trained on them and scored on the
real folders (:func:`scored_row`), beside the calibrated sets' rows at the same seeds; with
``--gloss-alone`` also on sets with the candidate's gloss and no light (what the light itself
does), and with the seeds a drifting exposure on the calibrated sets (:func:`exposure_row`). Nothing in
the simulator or the recorded sets changes.

``python -m lib.study.tape_light [--seeds 0 1] [--gloss-alone] [--export]`` (about 6 min on 2 cores with the
far-fade study's sets recorded, then about 10 min per seed) writes ``docs/studies/tape_light.json``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from lib import config
from lib.errors import ConfigError, DataError, one_line
from lib.study.floor_light import (BANDS, BETAS, LIGHT_SCALE_M, exposure_logs, follow_stats, frame_levels,  # noqa: F401
                                   lag_corr, light_field, mirrored, room_light, slow_share)

EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "tape_light.json"
"""Where ``--export`` writes the study."""
COMMAND = "python -m lib.study.tape_light"
LENSES = ("left", "right")


def _crops(images) -> list:
    """``images`` as 224x224 crops: real ones as they are, simulated ones through the real crop
    format (:func:`lib.data.dataset.to_real_format`)."""
    from lib.data.dataset import to_real_format
    return [im if im.shape[:2] == (224, 224) else to_real_format(im) for im in images]


def log_row(source: str, lens: str, log) -> dict:
    """:func:`follow_stats` of one DriveLog's ``lens`` frames (simulated ones through the real
    crop format first), with its stamps."""
    return {"source": source, "lens": lens, **follow_stats(frame_levels(_crops(log.images)), log.stamps_ns / 1e9)}


def real_rows(root: Path, lenses=LENSES) -> list[dict]:
    """:func:`log_row` of each real training folder and lens (the test and October folders only
    score, so they are not read here)."""
    from lib.data.real import read_real_folder
    from lib.study.calibration_features import check_fit_folder
    from lib.study.protocol import real_paths
    rows = []
    for folder in real_paths(Path(root))["train"]:
        check_fit_folder(folder)
        for lens in lenses:
            rows.append(log_row(f"real {Path(folder).name}", lens, read_real_folder(Path(folder), lens)))
    return rows


def set_rows(sets: dict, lenses=LENSES) -> list[dict]:
    """:func:`log_row` of the first ``pd_train`` bag of each of ``sets`` ({name: {set: bags}})."""
    from lib.data.sources import load_logs
    return [log_row(f"sim pd_train, {name}", lens, load_logs(s["pd_train"][:1], lens)[0])
            for name, s in sets.items() for lens in lenses]


def probe_rows(calibration, lenses=LENSES, n: int = 160, betas=BETAS) -> list[dict]:
    """The mirror probe: :func:`follow_stats` of ``n`` frames rendered with ``calibration`` at
    random places near the line (:func:`lib.study.tape_sheen.sim_crops`, the same places for
    every ``beta``), with the tape mirroring the floor by each of ``betas`` (:func:`mirrored`)."""
    from lib.sim.camera import StereoCamera
    from lib.study.tape_sheen import sim_crops
    rows = []
    for lens in lenses:
        for beta in betas:
            with mirrored(beta):
                crops = sim_crops(n, 0, lens, camera=StereoCamera("paper", seed=0, calibration=calibration))
            rows.append({"source": f"rendered, refitted sheen, tape mirrors the floor x{beta:g}", "lens": lens,
                         **follow_stats(frame_levels(crops))})
    return rows


AMPLITUDES = (0.05, 0.09, 0.13, 0.17)
"""The room-light probe's relative sds of the light field (0.1: the floor's brightness ±10 %)."""
GLOSS_FACTORS = (1.0, 0.6, 0.3)
"""The room-light probe's scales of the floor's own soft reflections (lib.sim.texture.GLOSS)."""
MATCH_SCALES = {"floor V sd": 3.0, "floor slow share": 0.1, "near tape V sd": 3.0, "near r": 0.1, "mid r": 0.1}
"""Statistics the room-light candidates are scored on against the real training folders, each
with the difference that counts as one unit (score: sum of squared units)."""


def light_run(amplitude: float, gloss_factor: float, frames: int = 900, seed: int = 0) -> dict:
    """The probes' short PD sets (:func:`lib.study.tape_ahead.pd_probe_runs`: ``frames`` per
    direction, left lens) recorded inside :func:`room_light` -> :func:`follow_stats` of the ccw
    run, the labels' statistics of both runs pooled and the detector's e jitter on the real
    files' format (mean of the runs)."""
    import tempfile
    from lib.study.experts import pool_stats
    from lib.study.format_study import real_format
    from lib.study.realstats import label_stats
    from lib.study.tape_ahead import pd_probe_runs
    from lib.study.timing_study import detector_jitter
    stats, jit, follow = [], [], None
    with tempfile.TemporaryDirectory(prefix="room-light-") as tmp, room_light(amplitude, gloss_factor):
        for direction, stamps, labels, images in pd_probe_runs(Path(tmp), frames, seed):
            crops = real_format(images)
            stats.append(label_stats(stamps, labels))
            jit.append(detector_jitter(crops, stamps, real=True)["robust_sd_d2_px"])
            if direction == "ccw":
                follow = follow_stats(frame_levels(crops), stamps)
    pooled = pool_stats(stats)
    return {"amplitude": float(amplitude), "gloss_factor": float(gloss_factor), **follow,
            "mean_abs_rate": pooled["mean_abs_rate"], "ac_0.2s": pooled["ac_0.2s"], "e_jitter_px": float(np.mean(jit))}


def match_score(row: dict, real: dict) -> float:
    """Sum over :data:`MATCH_SCALES` of the squared difference of ``row`` and ``real`` in units."""
    return float(sum(((row[k] - real[k]) / u) ** 2 for k, u in MATCH_SCALES.items()))


def real_reference(rows: list[dict], lens: str = "left") -> dict:
    """The real training folders' mean of :data:`MATCH_SCALES`' statistics on ``lens``."""
    real = [r for r in rows if r["source"].startswith("real") and r["lens"] == lens]
    return {k: float(np.mean([r[k] for r in real])) for k in MATCH_SCALES}


def light_rows(real: dict, amplitudes=AMPLITUDES, gloss_factors=GLOSS_FACTORS, frames: int = 900) -> list[dict]:
    """:func:`light_run` for the calibrated renderer (amplitude 0, gloss 1) and every candidate of
    ``amplitudes`` x ``gloss_factors``, each with its :func:`match_score` against ``real``
    (:func:`real_reference`); the labels are recorded, never scored."""
    cands = [(0.0, 1.0)] + [(a, g) for g in gloss_factors for a in amplitudes]
    return [{**r, "score": match_score(r, real)} for r in (light_run(a, g, frames) for a, g in cands)]


def real_labels(root: Path) -> list[dict]:
    """The real PD run's label statistics and the detector's e jitter on its left frames (the
    numbers :func:`light_rows` records beside its matched statistics)."""
    from lib.data.real import read_real_folder
    from lib.study.realstats import label_stats
    from lib.study.timing_study import detector_jitter
    log = read_real_folder(Path(root) / config.REAL_TRAIN_DIRS[0], "left")
    t = log.stamps_ns / 1e9
    st = label_stats(t, log.steering)
    return [{"source": f"real {Path(config.REAL_TRAIN_DIRS[0]).name}", "mean_abs_rate": st["mean_abs_rate"], "ac_0.2s": st["ac_0.2s"],
             "e_jitter_px": detector_jitter(log.images, t, real=True)["robust_sd_d2_px"]}]


def best_light(study: dict) -> dict:
    """The light candidate of ``study`` with the lowest :func:`match_score` (the calibrated
    renderer's row included)."""
    return min(study["light"], key=lambda r: r["score"])


def light_tag(amplitude: float, gloss_factor: float) -> str:
    """The folder and checkpoint tag of a room-light candidate's sets."""
    return f"light-a{amplitude:g}-g{gloss_factor:g}-s{LIGHT_SCALE_M:g}"


def light_sets(profile, amplitude: float, gloss_factor: float) -> dict:
    """The profile's four sets recorded inside :func:`room_light` under
    ``data/<profile>/light_probe/<tag>`` (reused while current) -> {set: bags}."""
    from lib.study.recording import ensure_datasets
    with room_light(amplitude, gloss_factor):
        return ensure_datasets(profile, root=config.data_dir() / profile.name / "light_probe" / light_tag(amplitude, gloss_factor))


def scored_row(profile, amplitude: float, gloss_factor: float, real_root: Path, seed: int, progress: bool = True) -> dict:
    """The calibration ablation's CNN-LSTM trained at ``seed`` on :func:`light_sets` and scored
    on the real folders (the track probes' row format, :func:`lib.study.track_variety._scored_row`)."""
    from lib.study.track_variety import _scored_row
    tag = light_tag(amplitude, gloss_factor)
    row = _scored_row(tag, f"none; a room light of sd {amplitude:g} over {LIGHT_SCALE_M:g} m, the floor's gloss x{gloss_factor:g}",
                      lambda p: light_sets(p, amplitude, gloss_factor), profile, real_root, progress, seed)
    return {"probe": tag, "amplitude": amplitude, "gloss_factor": gloss_factor, **row}


def exposure_tau_s(study: dict) -> float:
    """The exposure probe's time constant, s: the OU process whose correlation 1 s apart is the
    real training folders' mean floor-brightness correlation 1 s apart (left lens)."""
    ac = float(np.mean([r["floor ac 1s"] for r in study["rows"] if r["source"].startswith("real") and r["lens"] == "left"]))
    if not 0.0 < ac < 1.0:
        raise DataError(f"exposure_tau_s: the real floor's correlation 1 s apart is {ac:.3f}, needs 0..1")
    return -1.0 / math.log(ac)


def exposure_row(study: dict, profile, real_root: Path, seed: int, progress: bool = True) -> dict:
    """The calibration ablation's CNN-LSTM trained at ``seed`` on the calibrated sets through
    :func:`exposure_logs` (sd: the best room-light candidate's amplitude, :func:`best_light`;
    time constant :func:`exposure_tau_s`) and scored on the real folders."""
    from lib.study import calibration_ablation as ab
    from lib.study.recording import ensure_datasets
    from lib.study.stereo_study import lens_scores
    from lib.study.timing_study import row_checkpoint
    sd, tau = float(best_light(study)["amplitude"]), exposure_tau_s(study)
    tag = f"exposure-sd{sd:g}-tau{tau:.1f}"
    ckpt = row_checkpoint(profile, tag, seed)
    row = ab.train_and_score(ensure_datasets(profile), ckpt, Path(real_root), profile, progress, seed,
                             transform=lambda logs: exposure_logs(logs, seed, sd, tau))
    return {"probe": tag, "seed": seed, "exposure_sd": sd, "tau_s": tau, **row, **lens_scores(ckpt, Path(real_root), profile)}


def run(profile=None, real_root: Path | None = None) -> dict:
    """The study's measurements: the real rows, the recorded sets' rows, the mirror probe and the
    room-light candidates (:func:`light_rows`, matched to the real rows), with the real PD run's
    labels; the trained rows are :func:`main`'s (``--seeds``)."""
    from lib.study import tape_fade as tf
    from lib.study.protocol import require_real_root
    from lib.study.recording import data_version, ensure_datasets
    profile = profile or config.get_profile()
    root = Path(real_root) if real_root is not None else require_real_root("tape_light")
    cal, fits = tf.fit_candidate(root, "connected tape, k free")
    sets = {"calibrated sheen, paper track": ensure_datasets(profile)}
    for track in tf.TRACKS:
        sets[f"refitted sheen, {track}"] = tf.candidate_sets(profile, cal, tf.sets_tag(fits, track), track)
    rows = real_rows(root) + set_rows(sets) + probe_rows(cal)
    return {"profile": profile.name, "data_version": data_version(profile), "sheen_tag": tf.candidate_tag(fits),
            "rows": rows, "light": light_rows(real_reference(rows)), "real_labels": real_labels(root)}


def table(study: dict) -> list[dict]:
    """The study's rows as a short table (rounded)."""
    out = []
    for r in study["rows"]:
        out.append({"frames": r["source"], "lens": r["lens"], "floor V sd": round(r["floor V sd"], 1),
                    "floor: share of variance over 5 s": "" if r["floor slow share"] is None else round(r["floor slow share"], 2),
                    "floor: r 1 s apart": "" if r.get("floor ac 1s") is None else round(r["floor ac 1s"], 2),
                    **{f"{b} tape V sd": round(r[f"{b} tape V sd"], 1) for b in BANDS},
                    **{f"{b} tape on floor: slope / r": f"{r[f'{b} slope']:.2f} / {r[f'{b} r']:.2f}" for b in BANDS}})
    return out


LABEL_COLUMNS = {"mean_abs_rate": "PD label rate rad/s", "ac_0.2s": "PD label r at 0.2 s",
                 "e_jitter_px": "detector e jitter px"}
"""The recorded (never matched) columns of :func:`light_table` and their headings."""


def light_table(study: dict) -> list[dict]:
    """The room-light candidates with the real training folders' statistics first (rounded)."""
    real = real_reference(study["rows"])
    lab = study.get("real_labels", [{}])[0]
    first = {"room light sd": "real training folders (left)", "floor gloss x": "",
             **{k: round(v, 2) for k, v in real.items()},
             **{h: round(lab[k], 2) for k, h in LABEL_COLUMNS.items() if k in lab}, "score": ""}
    rows = [{"room light sd": r["amplitude"], "floor gloss x": r["gloss_factor"],
             **{k: round(r[k], 2) for k in MATCH_SCALES}, **{h: round(r[k], 2) for k, h in LABEL_COLUMNS.items()},
             "score": round(r["score"], 2)} for r in study["light"]]
    return [first, *rows]


def score_table(study: dict) -> list[dict]:
    """The best candidate's sim-trained CNN-LSTM beside the calibrated sets' at the same seeds
    (MSE rad²; the reference rows from docs/studies/real_track.json)."""
    keys = ("test_mse_rad2", "test_left_mse_rad2", "test_right_mse_rad2", "october_mse_rad2")
    ref = [{"sets": "calibrated (docs/studies/real_track.json)", "seed": r["seed"], **{k: r[k] for k in keys}}
           for r in study.get("reference_rows", [])]
    return ref + [{"sets": r["probe"], "seed": r["seed"], **{k: r[k] for k in keys}}
                  for r in [*study.get("scored", []), *study.get("exposure", [])]]


def series_figure(real_root: Path | None, profile=None, seconds: float = 40.0):
    """The floor's and the tape's median V over the first ``seconds`` of the real PD run (left
    lens; when ``real_root`` is given) and of the recorded ``pd_train``'s first bag
    (:func:`lib.study.floor_light.frame_levels`); returns the figure."""
    import matplotlib.pyplot as plt
    from lib.data.sources import load_logs
    from lib.study.recording import ensure_datasets
    runs = []
    if real_root is not None:
        from lib.data.real import read_real_folder
        runs.append(("real PD run", read_real_folder(Path(real_root) / config.REAL_TRAIN_DIRS[0], "left")))
    runs.append(("simulated pd_train", load_logs(ensure_datasets(profile or config.get_profile())["pd_train"][:1], "left")[0]))
    fig, axes = plt.subplots(1, len(runs), figsize=(6.2 * len(runs), 3.6), squeeze=False, sharey=True)
    for ax, (name, log) in zip(axes[0], runs):
        order = np.argsort(log.stamps_ns, kind="stable")
        t = (log.stamps_ns[order] - log.stamps_ns[order][0]) / 1e9
        keep = order[t <= seconds]
        lv = frame_levels(_crops(log.images[keep]))
        for j, (label, style) in enumerate((("floor, crop rows 160-224", "k-"), ("tape, near band", "r-"),
                                            ("tape, mid band", "m--"))):
            ax.plot(t[t <= seconds], lv[:, j], style, lw=1, label=label)
        ax.set_title(f"{name}, left lens", fontsize=9)
        ax.set_xlabel("time from the run's start, s")
    axes[0, 0].set_ylabel("median V of the pixels (0-255)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("The floor's and the tape's brightness frame by frame (224x224 crops, the tape's connected pixels)",
                 fontsize=10)
    fig.tight_layout()
    return fig


def load_export(path: Path = EXPORT_PATH) -> dict:
    """The exported study at ``path`` (DataError naming the file when missing or malformed)."""
    from lib.study.calibration_ablation import recorded_rows
    doc = recorded_rows(path, f"{COMMAND} --export", keys=("source", "lens", "near slope", "mid r"))
    if not isinstance(doc.get("light"), list) or not doc["light"]:
        raise DataError(f"{path}: no room-light candidates; run {COMMAND} --export")
    return doc


def main(argv=None) -> int:
    """``python -m lib.study.tape_light``: one JSON object per row, light candidate and probe row."""
    ap = argparse.ArgumentParser(prog=COMMAND, description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[],
                    help="train the best light candidate's CNN-LSTM at these seeds (about 10 min each; default none)")
    ap.add_argument("--gloss-alone", action="store_true",
                    help="also train on sets with the best candidate's gloss and no room light (what the light itself does)")
    ap.add_argument("--export", action="store_true", help=f"write {EXPORT_PATH.name} under docs/studies")
    args = ap.parse_args(argv)
    if any(s < 0 for s in args.seeds):
        raise ConfigError(f"--seeds {args.seeds}: seeds must be >= 0")
    from lib.study.protocol import require_real_root
    from lib.study.tape_fade import TRACKS, reference_rows
    profile, root = config.get_profile(), require_real_root("tape_light")
    study = run(profile, root)
    for r in study["rows"] + study["light"]:
        print(json.dumps(r), flush=True)
    best = best_light(study)
    cands = [(best["amplitude"], best["gloss_factor"])] if best["amplitude"] > 0 else []
    if args.gloss_alone and best["gloss_factor"] != 1.0:
        cands.append((0.0, best["gloss_factor"]))
    study["scored"] = [scored_row(profile, a, g, root, s) for a, g in cands for s in args.seeds]
    study["exposure"] = [exposure_row(study, profile, root, s) for s in args.seeds]
    study["reference_rows"] = [r for r in reference_rows(args.seeds) if r["track"] == TRACKS[0]]
    for r in study["scored"] + study["exposure"]:
        print(json.dumps(r), flush=True)
    if args.export:
        from lib.study.calibration_ablation import study_command, write_study
        print(write_study({**study, "command": study_command(COMMAND, argv)}, EXPORT_PATH))
    return 0


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    sys.exit(_cli())

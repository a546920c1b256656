"""Does the sim-to-real CNN-LSTM read the tape, or learn its track? Training sets spread over
several layouts (a side study of issue 12's sim-to-real figure of merit).

The profile's training sets are driven on one layout, the paper track; the real-track study
(:mod:`lib.study.real_track`) recorded them on the layout the real car drove instead, and the
model trained there read the real frames worse. Scored on the other layout's simulated
``pd_test``, both models are many times worse than on their own: a model trained on one layout
learns that layout. :func:`variety_sets` records the same sets (the same frame counts, experts,
timing and appearance) with each set cut into equal parts, one per layout of a list, and
:func:`run_probe` trains the calibration ablation's CNN-LSTM on them and scores it as every
probe (the real test folder, both lenses and each lens; the October folder; the sets' label
statistics). The layouts are tracks of :func:`lib.sim.trackgen.random_tracks` (seeded with
:data:`TRACK_SEED`, none of notebook 05's unseen ones), optionally with the paper track and the
reconstructed real track. :func:`real_track_probe` records them on the reconstructed track
alone, optionally with a steering trim (``--real-track``).

``python -m lib.study.track_variety [--random 4] [--with paper real_feb] [--real-track [--trim R]]
[--calibrated] [--seeds 0 1] [--export]`` prints one JSON row per probe and seed (``--export`` merges them into
``docs/studies/real_track.json``'s ``probes``).
"""
from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

from lib import config
from lib.errors import ConfigError, one_line

TRACK_SEED = 4242
"""Seed of :func:`lib.sim.trackgen.random_tracks` for the probe's layouts."""
MAX_LAYOUTS = 64
"""Most random layouts a probe may spread its sets over (each set then has 10-15 frames per layout)."""
NAMED = ("paper", "real_feb")
"""Layouts :func:`layouts` may add to the random ones: the paper track and the reconstructed one."""


def layouts(n_random: int = 4, named: tuple = ()) -> list[Path]:
    """Track files of ``n_random`` random layouts and the ``named`` ones (of :data:`NAMED`), under
    ``<data dir>/tracks`` (written once; :func:`lib.study.real_track.track_file`)."""
    from lib.sim.track import BUILTIN_TRACKS
    from lib.sim.trackgen import random_tracks
    from lib.study.real_track import track_file
    bad = [n for n in named if n not in NAMED]
    if bad or not (isinstance(n_random, int) and 0 <= n_random <= MAX_LAYOUTS) or n_random + len(named) < 1:
        raise ConfigError(f"track_variety: {n_random!r} random layouts (0..{MAX_LAYOUTS}) and named {list(named)} "
                          f"(of {', '.join(NAMED)}): need at least one layout")
    docs = [t.to_dict() for t in random_tracks(n_random, TRACK_SEED)]
    paths = [track_file(d) for d in docs]
    for name in named:
        if name == "paper":
            paths.append(BUILTIN_TRACKS["paper"])
        else:
            paths.append(track_file())
    return paths


def variety_sets(profile, tracks: list[Path], root: Path) -> dict[str, list[Path]]:
    """The profile's sets (:func:`lib.study.recording.record_specs`) with each set's frames cut
    into ``len(tracks)`` equal parts (rounded up), part k recorded on ``tracks[k]`` with the
    recording seeds shifted by 1000 k, under ``root/<k>`` (reused while current) ->
    {set name: every part's bags}."""
    from lib.study.recording import ensure_datasets
    n = len(tracks)
    sets: dict[str, list[Path]] = {}
    for k, track in enumerate(tracks):
        part = replace(profile, pd_train_frames=math.ceil(profile.pd_train_frames / n),
                       pd_test_frames=math.ceil(profile.pd_test_frames / n),
                       human_frames=math.ceil(profile.human_frames / n), seed=profile.seed + 1000 * k)
        for name, bags in ensure_datasets(part, track=str(track), root=Path(root) / str(k)).items():
            sets.setdefault(name, []).extend(bags)
    return sets


def run_probe(n_random: int = 4, named: tuple = (), profile=None, real_root=None, progress: bool = True,
              seed: int | None = None) -> dict:
    """Record :func:`variety_sets` on :func:`layouts`, train the calibration ablation's CNN-LSTM
    on them at training ``seed`` (None: the profile's) and score it: one row in the format of
    :func:`lib.study.stereo_study.run_probe`, with the layouts' names and lengths."""
    from lib.sim.track import load_track
    tracks = layouts(n_random, tuple(named))
    tag = f"layouts-{n_random}random" + "".join(f"+{n}" for n in named)
    row = _scored_row(tag, f"the sets spread over {len(tracks)} layouts",
                      lambda p: variety_sets(p, tracks, config.data_dir() / p.name / "track_probe" / tag),
                      profile, real_root, progress, seed)
    info = [load_track(str(t)) for t in tracks]
    return {"probe": tag, "layouts": [t.name for t in info], "layout_lengths_m": [round(t.length, 2) for t in info],
            **row}


def _scored_row(tag: str, undone: str, make_sets, profile, real_root, progress: bool, seed) -> dict:
    """``make_sets``' sets, the calibration ablation's CNN-LSTM trained on them at training
    ``seed`` (None: the profile's) beside the ablation's checkpoints under ``tag``, scored on
    the real folders (:func:`lib.study.timing_study.study_row`) and on each lens of the test
    folder (:func:`lib.study.stereo_study.lens_scores`)."""
    from lib.study import timing_study as ts
    from lib.study.stereo_study import lens_scores, scoring_root
    profile = profile or config.get_profile()
    root = scoring_root(real_root)
    seed = profile.seed if seed is None else int(seed)
    row = ts.study_row(tag, undone, make_sets, tag, profile, root, progress, seed)
    return {**row, **lens_scores(ts.row_checkpoint(profile, tag, seed), root, profile)}


def _real_track_name(path: Path, offset_rad: float) -> str:
    """The name of the reconstructed track's sets: the track file's, with the trim."""
    return path.stem + (f"_trim{offset_rad:+.3f}" if offset_rad else "")


def real_track_sets(profile, track_doc: dict | None = None, offset_rad: float = 0.0) -> tuple[str, dict]:
    """The profile's sets recorded on the reconstructed track (:func:`lib.study.real_track.track_file`)
    under ``data/<profile>/track_probe/<name>`` (reused while current), with the cars' steering
    trimmed by ``offset_rad`` (:func:`lib.study.tape_ahead.car_changes`; + the wheels point right
    of the command, so the command that drives straight is ``offset_rad``) -> (name, sets)."""
    from lib.study.real_track import track_file
    from lib.study.recording import ensure_datasets
    from lib.study.tape_ahead import car_changes
    path = track_file(track_doc)
    name = _real_track_name(path, offset_rad)
    with car_changes(offset_rad=offset_rad):
        return name, ensure_datasets(profile, track=str(path), root=config.data_dir() / profile.name / "track_probe" / name)


def real_track_probe(profile=None, real_root=None, progress: bool = True, seed: int | None = None,
                     track_doc: dict | None = None, offset_rad: float = 0.0) -> dict:
    """:func:`real_track_sets`, the calibration ablation's CNN-LSTM trained on them at training
    ``seed`` (None: the profile's) and scored on the real test folder (both lenses, each lens)
    and the October folder, with the recorded sets' label statistics: one row in the format of
    :func:`lib.study.stereo_study.run_probe`."""
    from lib.study.real_track import track_file
    name = _real_track_name(track_file(track_doc), offset_rad)
    trim = f", the steering trimmed {offset_rad:+.3f} rad" if offset_rad else ""
    row = _scored_row("track-" + name, f"the sets recorded on the reconstructed track{trim}",
                      lambda p: real_track_sets(p, track_doc, offset_rad)[1], profile, real_root, progress, seed)
    return {"probe": f"track {name}", "offset_rad": offset_rad, **row}


def cross_layout(row: dict, profile=None) -> dict:
    """A probe row's CNN-LSTM (``row["step"]`` and ``row["seed"]``) scored on simulated frames of
    other layouts: the ``pd_test`` set of the paper track (the profile's recorded one) and of the
    reconstructed track (:func:`real_track_sets`), both lenses, MSE rad²."""
    from lib.learning.evaluate import evaluate_checkpoint
    from lib.study import timing_study as ts
    from lib.study.recording import ensure_datasets
    profile = profile or config.get_profile()
    ckpt = ts.row_checkpoint(profile, None if row["step"] == "calibrated" else row["step"], int(row["seed"]))
    tests = {"paper": ensure_datasets(profile)["pd_test"], "real_feb": real_track_sets(profile)[1]["pd_test"]}
    return {f"sim_pd_test_{k}_mse_rad2": evaluate_checkpoint(ckpt, bags, "both", progress=False)["mse"]
            for k, bags in tests.items()}


def follow_rows(profile=None, names=("pd_train", "human_ccw")) -> list[dict]:
    """What the labels follow on the reconstructed track: :func:`lib.study.tape_ahead.run_row` of
    the first bag of each set of ``names`` recorded there (:func:`real_track_sets`, left lens,
    in the real files' format), as the tape-ahead study's rows of the paper track's sets."""
    from lib.data.sources import load_logs
    from lib.study.format_study import real_format
    from lib.study.tape_ahead import run_row
    _, sets = real_track_sets(profile or config.get_profile())
    return [run_row(f"sim {name} on the reconstructed track", load_logs(sets[name][:1], camera="left")[0], real_format)
            for name in names]


def _group(row: dict) -> int:
    """Table order: the calibrated sets, the reconstructed track's probes, the layouts'."""
    return 0 if row["probe"] == "as calibrated" else 1 if row["probe"].startswith("track ") else 2


def _layout_count(row: dict) -> int:
    """The number of random layouts of a layout probe's row (0 for the others)."""
    head = row["probe"].removeprefix("layouts-").split("random")[0]
    return int(head) if row["probe"].startswith("layouts-") and head.isdigit() else 0


def probe_name(row: dict) -> str:
    """A probe row's training sets in words."""
    if row["probe"] == "as calibrated":
        return "paper track (as calibrated)"
    if row["probe"].startswith("track "):
        trim = row.get("offset_rad") or 0.0
        return "reconstructed track" + (f", trim {trim:+.3f} rad" if trim else "")
    parts = row["probe"].removeprefix("layouts-").replace("random", " random").split("+")
    names = {"paper": "paper track", "real_feb": "reconstructed track"}
    return " + ".join(names.get(p, p) for p in parts) + " layouts" * (len(parts) == 1)


def probe_table(probes: list[dict], real: dict | None = None) -> list[dict]:
    """The probe rows as the notebook's table: sim-to-real MSE (rad²) on the real test folder
    (both lenses, each lens) and the October folder, the MSE on simulated frames of the paper and
    the reconstructed track (:func:`cross_layout`), and the recorded sets' label statistics,
    after the real runs' (``real``: {"pd": ..., "person": ...} of
    :func:`lib.study.realstats.label_stats`; None or missing: no real row)."""
    def rate(row, kind):
        ac = row[f"{kind}_ac_0.2s"]
        return f"{row[f'{kind}_rate_rad_s']:.2f} / " + (f"{ac:.2f}" if math.isfinite(ac) else "n/a")

    def sim(row, layout):
        value = row.get(f"sim_pd_test_{layout}_mse_rad2")
        return "" if value is None else f"{value:.2e}"
    out = []
    if real and "pd" in real and "person" in real:
        out.append({"training sets": "real runs (labels only)", "seed": "", "test MSE": "", "test left": "",
                    "test right": "", "October MSE": "", "sim pd_test, paper track": "",
                    "sim pd_test, reconstructed track": "",
                    "PD rate rad/s / ac 0.2 s": f"{real['pd']['mean_abs_rate']:.2f} / {real['pd']['ac_0.2s']:.2f}",
                    "person rate / ac": f"{real['person']['mean_abs_rate']:.2f} / {real['person']['ac_0.2s']:.2f}"})
    for r in sorted(probes, key=lambda r: (_group(r), _layout_count(r), r["probe"], r["seed"])):
        out.append({"training sets": probe_name(r),
                    "seed": r["seed"], "test MSE": f"{r['test_mse_rad2']:.2e}",
                    "test left": f"{r['test_left_mse_rad2']:.2e}", "test right": f"{r['test_right_mse_rad2']:.2e}",
                    "October MSE": f"{r['october_mse_rad2']:.2e}",
                    "sim pd_test, paper track": sim(r, "paper"), "sim pd_test, reconstructed track": sim(r, "real_feb"),
                    "PD rate rad/s / ac 0.2 s": rate(r, "pd"), "person rate / ac": rate(r, "person")})
    return out


def main(argv=None) -> int:
    """``python -m lib.study.track_variety [--random N] [--with NAME ...] [--seeds S ...] [--export]``."""
    ap = argparse.ArgumentParser(prog="python -m lib.study.track_variety", description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, default=4, help=f"random layouts (0..{MAX_LAYOUTS})")
    ap.add_argument("--with", dest="named", nargs="*", default=[], choices=NAMED, help="named layouts to add")
    ap.add_argument("--real-track", action="store_true",
                    help="record on the reconstructed track alone instead of the layouts")
    ap.add_argument("--trim", type=float, default=0.0, help="steering trim of --real-track's cars, rad")
    ap.add_argument("--calibrated", action="store_true", help="add the calibrated sets' row at each seed")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds")
    ap.add_argument("--export", action="store_true", help="merge the rows into docs/studies/real_track.json")
    args = ap.parse_args(argv)
    layouts(args.random, tuple(args.named))          # bad layouts: one line before anything runs
    if config.real_data_root() is None:
        raise ConfigError("the layout probes score on the real data: set RACECAR_REAL_DATA")
    rows = []
    for seed in args.seeds:
        if args.calibrated:
            from lib.study.stereo_study import calibrated_row
            rows.append(calibrated_row(seed=seed))
            print(json.dumps(rows[-1]))
        row = (real_track_probe(seed=seed, offset_rad=args.trim) if args.real_track
               else run_probe(args.random, tuple(args.named), seed=seed))
        rows.append(row)
        print(json.dumps(row))
    if args.export:
        from lib.study import real_track as rt
        doc = rt.load_export()
        doc["probes"] = [r if "sim_pd_test_paper_mse_rad2" in r else {**r, **cross_layout(r)}
                         for r in rt.merge_probes(doc["probes"], rows)]
        if "follow" not in doc:
            doc["follow"] = follow_rows()
        print(rt.write_doc(doc))
    return 0


def _cli(argv=None) -> int:
    """:func:`main` with the project's one-line errors (exit code 2)."""
    return one_line(main, argv)


if __name__ == "__main__":
    raise SystemExit(_cli())

"""The tape's far fade measured without the loose window's censoring (a side study of issue 12).

The sheen calibration (:mod:`lib.study.tape_sheen`) fits the tape's colour by distance to the
median S and V of the real tape's pixels that pass the loose red window. Far away most of the
real tape's pixels fail that window, so the median describes only its redder part: both
profiles then matched within 1-2 grey levels, while the simulated tape kept three times the real
tape's pixels inside the window at crop rows 80-96 and its reach stayed 30 rows too long (the
tape-input study's top rows, 56 / 88 against 89 / 124).

Here the tape is found without that censoring: the loose window's component grown through every
faintly red pixel 8-connected to it (:func:`lib.study.calibration_features.connected_tape`, a
hysteresis threshold), on both sides alike. Measured so, the real tape is paler than the
rendered one at every distance. The study fits the sheen both ways (:data:`METHODS`,
:func:`fit_candidate`): as the first calibration did (the loose window's pixels, Schlick's
scale k held at 1), and on the connected tape with k fitted free (then S, V and the grey g
through the renderer, :func:`lib.study.tape_sheen.refine`), and asks what each fitted tape does:

- to the statistic neither was fitted to: the loose window's pixels per band and the reach
  (:func:`reach_rows`, :func:`lib.study.detector_view.band_stats` and ``view_stats`` of each
  method's recorded ``pd_train`` against the real training folders);
- to the PD's labels and to sim-to-real: the profile's four sets recorded with a method's sheen
  (:func:`candidate_sets`, under ``data/<profile>/fade_probe/<tag>``), the calibration
  ablation's CNN-LSTM trained on them and scored on the real folders (:func:`probe_row`), beside
  the committed rows of the sets recorded the first way (:func:`reference_rows`).

``python -m lib.study.tape_fade [--seeds 0 1] [--methods ...] [--export]`` runs it (two minutes,
then 5-9 minutes per probe row) and writes ``docs/studies/tape_fade.json``.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import platform
import sys
from pathlib import Path

import numpy as np

from lib import cache, config
from lib.errors import ConfigError, DataError, one_line

EXPORT_PATH = Path(__file__).resolve().parents[2] / "docs" / "studies" / "tape_fade.json"
"""Where ``--export`` writes the study."""
LENSES = ("left", "right")
FAR_BANDS = ("40-80", "80-120", "120-160")
"""Crop-row bands of :func:`lib.study.detector_view.band_stats` shown in :func:`reach_rows`
(the far tape, where the two worlds differ)."""


METHODS = {"loose window, k 1": {"extent": "loose", "free_k": False},
           "connected tape, k free": {"extent": "connected", "free_k": True}}
"""How the sheen is fitted (:func:`lib.study.tape_sheen.calibration_section`'s ``extent`` and
``free_k``): the first calibration's way, and the uncensored one."""


def check_method(name: str) -> dict:
    """The options of method ``name`` (:data:`METHODS`), or ConfigError naming the choices."""
    if name not in METHODS:
        raise ConfigError(f"method {name!r}: needs one of {', '.join(repr(m) for m in METHODS)}")
    return METHODS[name]


def fit_candidate(real_root: Path, method: str = "connected tape, k free", iterations: int = 4,
                  calibration=None) -> tuple:
    """The sheen fitted by ``method`` (:data:`METHODS`) on the two real training folders, per lens
    (:func:`lib.study.tape_sheen.calibration_section`: the analytic fit, then S, V and g through
    the renderer) -> (candidate Calibration, the section: {lens: fit with its analytic start,
    rendered residual and the real and rendered profiles})."""
    from lib.sim.calib import load_calibration
    from lib.study import tape_sheen as ts
    from lib.study.protocol import real_paths
    opts = check_method(method)
    cal = calibration or load_calibration()
    folders = real_paths(Path(real_root))["train"]
    fits = ts.calibration_section(folders, calibration=cal, iterations=iterations, **opts)
    for lens, f in fits.items():
        cal = ts.with_sheen(cal, lens, f["base_sat"], f["base_val"], f["k"], f["g"])
    return cal, fits


def candidate_tag(fits: dict) -> str:
    """A short name of a candidate's values (its sets' folder and its checkpoints' tag)."""
    values = {lens: [round(float(f[k]), 3) for k in ("k", "g", "base_val", "base_sat")] for lens, f in fits.items()}
    return "fade-" + cache.content_key(values, length=8)


@contextlib.contextmanager
def rendered_with(calibration):
    """Inside the block every World of this process that builds its own camera renders with
    ``calibration`` (a lib.sim.calib.Calibration); restored on exit, also after an error. A probe
    for this process only: worker processes do not see it."""
    from lib.sim import world
    from lib.sim.camera import StereoCamera
    from lib.sim.track import load_track
    saved, built = world.camera_for, {}

    def camera_for(track, texture_seed: int = 0):
        trk = load_track(track)
        key = (trk.key, texture_seed)
        if key not in built:
            built[key] = StereoCamera(trk, seed=texture_seed, calibration=calibration)
        return built[key]
    world.camera_for = camera_for
    try:
        yield
    finally:
        world.camera_for = saved


TRACKS = ("paper track", "reconstructed track, trimmed")
"""Where a candidate's sets are recorded: the paper track (the calibrated sets' layout), or the
reconstructed real track with the real PD run's measured steering trim (docs/DECISIONS.md,
"Where the real car drove"; :func:`lib.study.tape_input.training_sets`' third sets)."""


def check_track(name: str) -> str:
    """``name`` if it is one of :data:`TRACKS`, else ConfigError naming the choices."""
    if name not in TRACKS:
        raise ConfigError(f"track {name!r}: needs one of {', '.join(repr(t) for t in TRACKS)}")
    return name


def sets_tag(fits: dict, track: str = TRACKS[0]) -> str:
    """The folder and checkpoint tag of a candidate's sets on ``track``."""
    if check_track(track) == TRACKS[0]:
        return candidate_tag(fits)
    from lib.study.real_track import track_file
    from lib.study.tape_input import measured_trim
    return f"{candidate_tag(fits)}-track-{track_file().stem}_trim{measured_trim():+.3f}"


def candidate_sets(profile, calibration, tag: str, track: str = TRACKS[0]) -> dict:
    """The profile's four sets recorded with ``calibration`` on ``track`` (:data:`TRACKS`) under
    ``data/<profile>/fade_probe/<tag>`` (reused while current) -> {set: bags}."""
    from lib.study.recording import ensure_datasets
    root = config.data_dir() / profile.name / "fade_probe" / tag
    if check_track(track) == TRACKS[0]:
        with rendered_with(calibration):
            return ensure_datasets(profile, root=root)
    from lib.study.real_track import track_file
    from lib.study.tape_ahead import car_changes
    from lib.study.tape_input import measured_trim
    with rendered_with(calibration), car_changes(offset_rad=measured_trim()):
        return ensure_datasets(profile, track=str(track_file()), root=root)


def _view_row(source: str, lens: str, view: dict) -> dict:
    bands = {b["band"]: b for b in view["bands"]}
    return {"source": source, "lens": lens, "frames": view["frames"], "found_%": view["found_%"],
            "top_row": view["top_row"], "top_row_jitter": view["top_row_jitter"],
            "e_px": view["e_px"], "e_px_jitter": view["e_px_jitter"],
            **{f"loose px {b}": bands[b]["tape_px_per_frame"] for b in FAR_BANDS if b in bands}}


def reach_rows(real_root: Path, sets: dict, lenses=LENSES) -> list[dict]:
    """The detector's contour and the loose window's far tape (:mod:`lib.study.detector_view`)
    on the real training folders and on the ``pd_train`` bags of each of ``sets`` ({name: {set:
    bags}}), per lens: frames with the line found, its top row (640x360) with its jitter, the
    detector's e (px) with its jitter and the loose window's tape pixels per frame in
    :data:`FAR_BANDS`."""
    from lib.study.detector_view import pooled, real_view, sim_view
    rows = []
    for lens in lenses:
        real = [{k: v for k, v in r.items() if k not in ("frames_of", "kind", "lens", "tape_width_m")}
                for r in real_view(Path(real_root), lens)]
        rows.append(_view_row("real training folders", lens, pooled(real)))
        for name, s in sets.items():
            rows.append(_view_row(f"sim pd_train, {name}", lens, sim_view(s["pd_train"], lens)))
    return rows


def probe_row(profile, calibration, fits: dict, real_root: Path, seed: int | None = None,
              progress: bool = True, method: str = "connected tape, k free", track: str = TRACKS[0]) -> dict:
    """The calibration ablation's CNN-LSTM trained at ``seed`` on :func:`candidate_sets` (on
    ``track``) and scored on the real folders, with the recorded sets' label statistics: a row
    in the format of the track probes (:func:`lib.study.track_variety._scored_row`)."""
    from lib.study.track_variety import _scored_row
    tag = sets_tag(fits, track)
    row = _scored_row(tag, f"none; the tape's sheen fitted by {method}, the sets on the {track}",
                      lambda p: candidate_sets(p, calibration, tag, track), profile, real_root, progress, seed)
    return {"probe": tag, "method": method, "track": track, **row}


def fit_rows(fits: dict) -> list[dict]:
    """The fitted values per method and lens ({method: section})."""
    return [{"method": m, "lens": lens, "k": f["k"], "g": f["g"], "tape S": f["base_sat"], "tape V": f["base_val"],
             "rms rendered": f["rms_rendered"], "analytic k (free)": f["analytic_free_k"]["k"],
             "analytic g (free)": f["analytic_free_k"]["g"]}
            for m, sec in fits.items() for lens, f in sec.items()]


def reference_rows(seeds) -> list[dict]:
    """The real-track study's committed probe rows at ``seeds`` of the sets on :data:`TRACKS`
    recorded with the first method's sheen (docs/studies/real_track.json: ``as calibrated`` and
    the reconstructed track with the trim; the same CNN-LSTM, scored as :func:`probe_row`
    scores), with that file's data version; [] without them."""
    from lib.study import real_track as rt
    try:
        doc = rt.load_export()
    except DataError:
        return []
    from lib.study.tape_input import measured_trim
    names = {"as calibrated": TRACKS[0], f"track real_feb_trim{measured_trim():+.3f}": TRACKS[1]}
    return [{**r, "method": "loose window, k 1 (docs/studies/real_track.json)", "track": names[r["probe"]],
             "data_version": doc.get("data_version")}
            for r in doc.get("probes", []) if r.get("probe") in names and r.get("seed") in tuple(seeds)]


def label_rows(sets: dict) -> list[dict]:
    """The recorded labels' mean abs rate and autocorrelation at 0.2 s per expert (left lens,
    :func:`lib.study.calibration_ablation._label_row`) for each of ``sets`` ({name: {set: bags}})."""
    from lib.study.calibration_ablation import _label_row
    return [{"sets": name, **_label_row(s)} for name, s in sets.items()]


def run(profile=None, real_root: Path | None = None, seeds=(0,), methods=("connected tape, k free",),
        tracks=TRACKS, progress: bool = True) -> dict:
    """The whole study: both methods' fits, their profiles measured both ways, the reach and the
    labels of each method's sets on each track, and one probe row per training seed for each of
    ``methods`` on each of ``tracks``."""
    from lib.study.protocol import require_real_root
    from lib.study.recording import data_version
    from lib.study import tape_sheen as ts
    from lib.sim.camera import StereoCamera
    profile = profile or config.get_profile()
    methods = [m for m in methods if check_method(m)]
    tracks = [t for t in tracks if check_track(t)]
    root = Path(real_root) if real_root is not None else require_real_root("tape_fade")
    cands = {m: fit_candidate(root, m) for m in METHODS}
    fitted_on = {opts["extent"]: m for m, opts in METHODS.items()}   # each extent's real profile, as fitted
    profiles = {}
    for lens in LENSES:   # each lens's frames rendered once (a fresh camera: its own noise stream), measured both ways
        crops = {m: ts.sim_crops(lens=lens, camera=StereoCamera("paper", seed=0, calibration=cal))
                 for m, (cal, _) in cands.items()}
        profiles[lens] = {extent: {"real": cands[fitted_on[extent]][1][lens]["profile"],
                                   **{m: ts.band_profile(c, extent) for m, c in crops.items()}}
                          for extent in ("connected", "loose")}
    sets = {f"{m}, {t}": candidate_sets(profile, cal, sets_tag(fits, t), t)
            for m, (cal, fits) in cands.items() for t in TRACKS}
    rows = [probe_row(profile, *cands[m], root, seed, progress, m, t) for m in methods for t in tracks for seed in seeds]
    return {"profile": profile.name, "data_version": data_version(profile),
            "tags": {f"{m}, {t}": sets_tag(f, t) for m, (_, f) in cands.items() for t in TRACKS},
            "fit": fit_rows({m: f for m, (_, f) in cands.items()}), "profiles": profiles,
            "reach": reach_rows(root, sets), "labels": label_rows(sets), "rows": rows,
            "reference_rows": reference_rows(seeds)}


def load_export(path: Path = EXPORT_PATH) -> dict:
    """The exported study at ``path``; DataError naming the file when it is missing or malformed
    (:func:`lib.study.calibration_ablation.recorded_rows`'s checks, plus its profiles and reach)."""
    from lib.study.calibration_ablation import recorded_rows
    doc = recorded_rows(path, "python -m lib.study.tape_fade --seeds 0 1 --export", ("method", "track", "seed"))
    if not isinstance(doc.get("profiles"), dict) or not isinstance(doc.get("reach"), list):
        raise DataError(f"{path}: not a tape-fade study (needs its profiles and reach rows)")
    return doc


def profile_figure(study: dict, lens: str = "left"):
    """The tape's median S and V by distance on ``lens``, measured two ways (left: the tape's
    connected pixels; right: only those inside the loose window), for the real training folders
    and for frames rendered with each method's sheen. Returns the figure."""
    import matplotlib.pyplot as plt
    if lens not in study["profiles"]:
        raise ConfigError(f"profile_figure: lens must be one of {sorted(study['profiles'])}, not {lens!r}")
    fig, axes = plt.subplots(2, 2, figsize=(10.5, 6.2), sharex=True)
    for col, (extent, title) in enumerate((("connected", "the tape's connected pixels"),
                                           ("loose", "only the pixels inside the loose window"))):
        prof = study["profiles"][lens][extent]
        for name, bands in prof.items():
            rows = [(0.5 * sum(int(v) for v in b["band"].split("-")), b["S"], b["V"]) for b in bands if b["px"] > 0]
            x, sat, val = (np.array(c, float) for c in zip(*rows)) if rows else ([], [], [])
            style = dict(color="k", marker="o") if name == "real" else dict(marker="s", ls="--")
            label = "real training folders" if name == "real" else f"rendered, sheen fitted by {name}"
            axes[0, col].plot(x, sat, ms=4, label=label, **style)
            axes[1, col].plot(x, val, ms=4, label=label, **style)
        axes[0, col].set_title(f"measured on {title}", fontsize=9)
        axes[1, col].set_xlabel("224x224 crop row, band centre (far → near)")
        axes[0, col].set_ylabel("tape S, median (0-255)")
        axes[1, col].set_ylabel("tape V, median (0-255)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"The tape's colour by distance, {lens} lens: a median inside the loose window hides the far fade",
                 fontsize=10)
    fig.tight_layout()
    return fig


def reach_table(study: dict) -> list[dict]:
    """The study's :func:`reach_rows` as a short table (rounded)."""
    out = []
    for r in study["reach"]:
        out.append({"frames": r["source"], "lens": r["lens"], "line found %": round(r["found_%"], 1),
                    "contour top row (jitter)": f"{r['top_row']:.0f} ({r['top_row_jitter']:.2f})",
                    "e jitter px": round(r["e_px_jitter"], 2),
                    **{k.replace("loose px", "loose-window px per frame, crop rows"): round(v, 1)
                       for k, v in r.items() if k.startswith("loose px")}})
    return out


def fit_table(study: dict) -> list[dict]:
    """The study's fitted sheen per method and lens (rounded)."""
    return [{"method": r["method"], "lens": r["lens"], "Fresnel scale k": round(r["k"], 2),
             "mirrored grey g": round(r["g"], 1), "tape S": round(r["tape S"], 1), "tape V": round(r["tape V"], 1),
             "rms rendered (grey levels)": round(r["rms rendered"], 2)} for r in study["fit"]]


def score_table(study: dict) -> list[dict]:
    """The sim-trained CNN-LSTM's real-frame scores per method, track and seed: the study's rows
    and the committed reference rows of the first method (MSE rad²)."""
    keys = ("test_mse_rad2", "test_left_mse_rad2", "test_right_mse_rad2", "october_mse_rad2")
    return [{"sheen fitted by": r["method"], "sets on the": r["track"], "seed": r["seed"],
             **{k: r[k] for k in keys}} for r in [*study["rows"], *study.get("reference_rows", [])]]


def export(study: dict, path: Path = EXPORT_PATH, command: str = "") -> Path:
    """Write ``study`` as JSON (atomically) with the commands its rows came from and the machine."""
    from lib.study.calibration_ablation import study_command, write_study
    previous = ""
    if Path(path).exists():
        with contextlib.suppress(OSError, ValueError, AttributeError):
            previous = json.loads(Path(path).read_text()).get("command", "")
    doc = {"command": study_command("python -m lib.study.tape_fade", command, previous),
           "machine": platform.platform(), **study}
    return write_study(json.loads(json.dumps(doc, default=float)), path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lib.study.tape_fade", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="training seeds of the probe rows")
    ap.add_argument("--methods", nargs="+", default=["connected tape, k free"],
                    help=f"the methods whose sets train probe rows (of {', '.join(repr(m) for m in METHODS)})")
    ap.add_argument("--tracks", nargs="+", default=list(TRACKS),
                    help=f"the tracks whose sets train probe rows (of {', '.join(repr(t) for t in TRACKS)})")
    ap.add_argument("--export", action="store_true", help=f"write {EXPORT_PATH.relative_to(EXPORT_PATH.parents[2])}")
    args = ap.parse_args(argv)
    study = run(seeds=tuple(args.seeds), methods=tuple(args.methods), tracks=tuple(args.tracks))
    print(json.dumps({"tags": study["tags"], "fit": study["fit"], "rows": study["rows"]}, default=float, indent=1))
    if args.export:
        print(export(study, command=sys.argv[1:] if argv is None else argv))
    return 0


def _cli(argv=None) -> int:
    try:
        return main(argv)
    except (ConfigError, OSError) as exc:
        print(one_line(exc), file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(_cli())

"""The calibration ablation: sets recorded with one calibration step undone, the study's rows,
its exported file and its command line; and the recipe study's exported tables."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from lib import config
from lib.cli import main
from lib.data.sources import load_logs
from lib.errors import ConfigError, DataError
from lib.study import calibration_ablation as abl
from lib.study import recipe_study
from lib.study.recording import RecordSpec, Undo, record_set

FRAMES = 12


def _record(tmp_path, controller, undo=None, name="s"):
    spec = RecordSpec(name, controller, FRAMES, "ccw", 0.0, 5)
    return record_set(spec, tmp_path / name, undo=undo)


def _left_intervals_ms(paths):
    lg = load_logs(paths, "left")[0]
    return np.diff(lg.stamps_ns) / 1e6


def test_undo_timing_gives_exact_40_ms_frames(tmp_path):
    real_like = _left_intervals_ms(_record(tmp_path, "pd", name="a"))
    undone = _left_intervals_ms(_record(tmp_path, "pd", Undo(timing=True), name="b"))
    assert np.allclose(undone, config.DT * 1e3)
    assert not np.allclose(real_like, config.DT * 1e3)     # the calibrated sets have the real jitter


def test_undo_geometry_changes_the_frames_and_raw_frames_skip_the_jpeg(tmp_path):
    cal = load_logs(_record(tmp_path, "pd", name="a"), "right")[0]
    geo = load_logs(_record(tmp_path, "pd", Undo(geometry=abl.UNCALIBRATED_GEOMETRY), name="b"),
                    "right")[0]
    assert cal.images[0].shape == geo.images[0].shape
    assert np.abs(cal.images[0].astype(int) - geo.images[0].astype(int)).mean() > 5
    raw = _record(tmp_path, "pd", Undo(raw_frames=True), name="c")
    jpg = _record(tmp_path, "pd", name="d")
    def types(paths):
        from rosbags.highlevel import AnyReader
        with AnyReader([paths[0]]) as reader:
            return {c.msgtype for c in reader.connections}

    assert any("CompressedImage" in t for t in types(jpg))
    assert not any("CompressedImage" in t for t in types(raw))


def test_undo_person_steers_continuously(tmp_path):
    fitted = load_logs(_record(tmp_path, "manual", name="a"), "left")[0].steering
    cont = load_logs(_record(tmp_path, "manual", Undo(person=dict(abl.CONTINUOUS_PERSON)), name="b"),
                     "left")[0].steering
    assert not np.array_equal(fitted, cont)


def test_undo_sheen_and_width_change_the_tape(tmp_path):
    # the first frame of each set shows the same start pose: only the tape's look differs
    from lib.study.calibration_features import to_crop
    from lib.study.tape_sheen import band_profile
    first = {name: load_logs(_record(tmp_path, "pd", undo, name=name), "left")[0].images[0]
             for name, undo in (("cal", None), ("plain", Undo(sheen=True)),
                                ("wide", Undo(tape_width_m=abl.UNFITTED_TAPE_WIDTH_M)))}
    prof = {k: band_profile([to_crop(v)]) for k, v in first.items()}
    far = [i for i, b in enumerate(prof["cal"]) if b["px"] >= 20 and prof["plain"][i]["px"] >= 20][:3]
    assert far and all(prof["plain"][i]["S"] > prof["cal"][i]["S"] + 5 for i in far)   # no sheen: redder far tape
    px = {k: sum(b["px"] for b in p) for k, p in prof.items()}
    assert px["wide"] > 1.1 * px["cal"]                                                    # 0.048 m > 0.038 m
    assert Undo(sheen=True).tag() == {"sheen": True}


def test_undo_tag_names_only_what_is_undone():
    assert Undo().tag() == {}
    assert Undo(timing=True).tag() == {"timing": True}
    assert Undo(geometry=abl.UNCALIBRATED_GEOMETRY).tag()["geometry"]["height"] == 0.22


def test_steps_and_ratios():
    assert abl.check_steps(["geometry", "timing"]) == ["geometry", "timing"]
    with pytest.raises(ConfigError, match="unknown calibration step 'glare'"):
        abl.check_steps(["glare"])
    with pytest.raises(ConfigError, match="no calibration step"):
        abl.check_steps([])
    rows = abl.with_ratios([{"step": "calibrated", "test_mse_rad2": 0.02, "october_mse_rad2": 0.01},
                            {"step": "timing", "test_mse_rad2": 0.03, "october_mse_rad2": 0.005}])
    assert rows[1]["test_vs_calibrated"] == pytest.approx(1.5)
    assert rows[1]["october_vs_calibrated"] == pytest.approx(0.5)


def _doc(profile="default"):
    return {"profile": profile, "command": "c", "data_version": "x",
            "rows": [{"step": "calibrated", "test_mse_rad2": 0.02, "october_mse_rad2": 0.007},
                     {"step": "geometry", "test_mse_rad2": 0.03, "october_mse_rad2": 0.009}]}


def test_recorded_rows_export_and_agreement(tmp_path):
    path = tmp_path / "a.json"
    with pytest.raises(DataError, match="a.json: no study rows .*calibration-ablation --export"):
        abl.recorded_rows(path)
    with pytest.raises(DataError, match="run python -m lib.study.timing_study --export"):
        abl.recorded_rows(path, "python -m lib.study.timing_study --export")
    path.write_text(json.dumps({"rows": [{"step": "x"}]}))
    with pytest.raises(DataError, match="malformed"):
        abl.recorded_rows(path)
    rows = _doc()["rows"]
    abl.export(rows, config.PROFILES["smoke"], path)
    doc = abl.recorded_rows(path)
    assert doc["rows"] == rows and doc["profile"] == "smoke" and doc["data_version"]
    s2r = {"test, both lenses": {"mse": 0.02}, "cross-day (left)": {"mse": 0.007}}
    default = config.PROFILES["default"]
    assert "reproduces" in abl.agreement(_doc(), s2r, default)
    off = {**s2r, "test, both lenses": {"mse": 0.021}}
    assert "data version x" in abl.agreement(_doc(), off, default)            # another simulator's study
    same_sets = {**_doc(), "data_version": abl.data_version(default)}
    assert "recipe changed" in abl.agreement(same_sets, off, default)         # 5 %: not a machine's rounding
    close = {**s2r, "cross-day (left)": {"mse": 0.007 * 1.0007}}
    assert "agrees with the study's calibrated row within 0.07 %" in abl.agreement(same_sets, close, default)
    assert "not this run's model" in abl.agreement(_doc(), s2r, config.PROFILES["smoke"])
    other = {**_doc(), "rows": [{"input": "frames"}]}                          # another study's row of model 2
    assert "no calibrated row" in abl.agreement(other, s2r, default)
    ref = {"test_mse_rad2": 0.02, "october_mse_rad2": 0.007}
    assert "reproduces" in abl.agreement(other, s2r, default, ref=ref)


def test_ablation_figure_has_labelled_axes():
    fig = abl.ablation_figure(_doc()["rows"], constant_mse=0.0155)
    ax = fig.axes[0]
    assert "rad²" in ax.get_ylabel() and len(ax.patches) == 4
    assert [t.get_text() for t in ax.get_xticklabels()] == ["calibrated", "geometry\nundone"]


def test_the_committed_study_has_every_step():
    doc = abl.recorded_rows()
    assert sorted(r["step"] for r in doc["rows"]) == sorted(abl.STEPS)
    assert all(r["test_mse_rad2"] > 0 and r["october_mse_rad2"] > 0 for r in doc["rows"])


@pytest.mark.parametrize("args, message", [
    (["--steps", "glare"], "unknown calibration step 'glare'"),
    (["--steps", ","], "no calibration step given"),
])
def test_cli_bad_arguments_are_one_line(args, message, capsys, monkeypatch):
    monkeypatch.setenv("RACECAR_REAL_DATA", "/nonexistent")
    assert main(["calibration-ablation", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message in err


def test_cli_needs_the_real_data(capsys, monkeypatch):
    monkeypatch.delenv("RACECAR_REAL_DATA", raising=False)
    assert main(["calibration-ablation", "--steps", "timing"]) == 2
    assert "set RACECAR_REAL_DATA" in capsys.readouterr().err


def test_recipe_tables_and_export(tmp_path, monkeypatch):
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    with pytest.raises(DataError, match="no study rows to export"):
        recipe_study.export(tmp_path / "r.json")
    folder = recipe_study.study_dir("cnn_lstm")
    folder.mkdir(parents=True)
    row = lambda lever, mse: {"model": "cnn_lstm", "lever": lever, "val_mse": mse}  # noqa: E731
    scored = {"model": "cnn_lstm", "lever": "baseline", "test": {"mse": 2e-3, "within_5deg": 92.0},
              "october_left": {"mse": 4e-3}, "october_over_test": 2.0}
    (folder / "study.json").write_text(json.dumps([row("baseline", 3e-3), row("cosine", 9e-3),
                                                   row("cosine", 2.4e-3), scored]))
    doc = recipe_study.recorded_study(recipe_study.export(tmp_path / "r.json"))
    table = recipe_study.study_table(doc)
    assert [r["lever"] for r in table] == ["baseline", "cosine"]     # the latest row per lever
    assert table[1]["vs_baseline_%"] == pytest.approx(-20.0)
    assert recipe_study.scored_table(doc)[0]["october_over_test"] == 2.0
    with pytest.raises(DataError, match="malformed"):
        (tmp_path / "bad.json").write_text(json.dumps({"trained": [], "scored": []}))
        recipe_study.recorded_study(tmp_path / "bad.json")
    # a later study of another model adds its rows; a rerun lever replaces only its own row
    other = recipe_study.study_dir("cnn")
    other.mkdir(parents=True)
    (other / "study.json").write_text(json.dumps([{"model": "cnn", "lever": "baseline", "val_mse": 5e-3}]))
    (folder / "study.json").write_text(json.dumps([row("cosine", 2.7e-3)]))
    doc = recipe_study.recorded_study(recipe_study.export(tmp_path / "r.json"))
    got = {(r["model"], r["lever"]): r["val_mse"] for r in recipe_study.study_table(doc)}
    assert got == {("cnn_lstm", "baseline"): 3e-3, ("cnn_lstm", "cosine"): 2.7e-3, ("cnn", "baseline"): 5e-3}
    assert len(recipe_study.scored_table(doc)) == 1
    # a lever built on z-scored labels is compared with the default recipe's row too
    (folder / "study.json").write_text(json.dumps([
        {**row("zscore_labels", 2e-3), "changes": {"label_zscore": True}},
        {**row("zscore_epochs_x2", 1.5e-3), "changes": {"label_zscore": True, "seq_epochs": 14}}]))
    table = recipe_study.study_table(recipe_study.recorded_study(recipe_study.export(tmp_path / "r.json")))
    by = {(r["model"], r["lever"]): r for r in table}
    assert [r["lever"] for r in table if r["model"] == "cnn_lstm"][:2] == ["baseline", "zscore_labels"]
    assert by["cnn_lstm", "zscore_epochs_x2"]["vs_zscore_labels_%"] == pytest.approx(-25.0)
    assert by["cnn_lstm", "zscore_epochs_x2"]["vs_baseline_%"] == pytest.approx(-50.0)
    assert by["cnn_lstm", "zscore_labels"]["vs_zscore_labels_%"] is None
    assert by["cnn_lstm", "cosine"]["vs_zscore_labels_%"] is None


def test_recipe_variants_combine_their_parts():
    prof, cfg, levers, warm = recipe_study.variant_changes("cnn_node", "zscore_stacked_66x200")
    assert (prof, levers, warm) == ({}, {"label_zscore": True}, None)
    assert cfg == recipe_study.CFG_VARIANTS["cnn_node"]["stacked_66x200"]
    prof, cfg, levers, warm = recipe_study.variant_changes("cnn_lstm", "zscore_epochs_x2")
    base = config.get_profile("default")
    changed = dataclasses.replace(base, **prof)
    assert changed.label_zscore and changed.seq_epochs == 2 * base.seq_epochs
    assert changed.cnn_epochs == 2 * base.cnn_epochs
    assert recipe_study.variant_changes("cnn_lstm", "sim_pretrain")[3] == "cnn_lstm_sim"
    with pytest.raises(ConfigError, match="unknown variant 'zscore_stacked_66x200' for cnn_lstm"):
        recipe_study.variant_changes("cnn_lstm", "zscore_stacked_66x200")


def test_recipe_study_cli_errors_are_one_line(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("RACECAR_REAL_DATA", str(tmp_path))
    assert recipe_study._cli(["--model", "cnn", "--variants", "nope"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "unknown variant 'nope' for cnn" in err


def test_the_committed_recipe_study_has_a_baseline_per_model():
    doc = recipe_study.recorded_study()
    table = recipe_study.study_table(doc)
    models = {r["model"] for r in table}
    assert models == set(recipe_study.MODEL_CFG)
    for m in models:
        base = [r for r in table if r["model"] == m and r["lever"] == "baseline"]
        assert len(base) == 1 and base[0]["vs_baseline_%"] == 0.0 and base[0]["val_mse"] > 0
    assert all(r["test_mse_rad2"] > 0 and r["october_mse_rad2"] > 0
               for r in recipe_study.scored_table(doc))


def test_cli_defaults_match_the_study():
    from lib.cli import calibrate
    assert calibrate.EXPORT_DEFAULT.resolve() == abl.EXPORT_PATH.resolve()
    parser = __import__("lib.cli", fromlist=["build_parser"]).build_parser()
    args = parser.parse_args(["calibration-ablation"])
    assert args.steps.split(",") == list(abl.STEPS)


def test_a_study_file_names_every_command_and_a_rerun_replaces_its_own(tmp_path):
    import json as _json
    from lib.study.calibration_ablation import study_command, write_study
    first = study_command("python -m lib.study.x", ["--seeds", "0", "--export"])
    assert first == "python -m lib.study.x --seeds 0 --export"
    both = study_command("python -m lib.study.x", ["--inputs", "tape mask only", "--export"], first)
    assert both == first + "; python -m lib.study.x --inputs 'tape mask only' --export"
    assert study_command("python -m lib.study.x", ["--seeds", "0", "--export"], both) == \
        "python -m lib.study.x --inputs 'tape mask only' --export; " + first
    path = write_study({"rows": [1]}, tmp_path / "s.json")
    assert _json.loads(path.read_text()) == {"rows": [1]} and path.read_text().endswith("\n")

"""The model zoo: named recipes trained once per profile."""
import dataclasses

import pytest

from lib import config
from lib.study import zoo
from lib.errors import ConfigError
from lib.study import recording


def test_every_recipe_is_well_formed():
    from lib.models import MODEL_NAMES
    for key, r in zoo.RECIPES.items():
        assert r.model in MODEL_NAMES and r.data in ("sim", "real") and r.camera in ("left", "right", "both")
        if r.data == "sim":
            names = {s.name for s in recording.record_specs(config.PROFILES["smoke"])
                     + recording.fast_specs(config.PROFILES["smoke"])}
            assert set(r.sets) <= names, key
        else:
            assert set(r.sets) <= set(zoo.REAL_FOLDERS), key


def test_unknown_recipe_and_missing_real_data(monkeypatch):
    with pytest.raises(ConfigError, match="unknown model 'nope'"):
        zoo.recipe("nope")
    monkeypatch.delenv("RACECAR_REAL_DATA", raising=False)
    with pytest.raises(ConfigError, match="RACECAR_REAL_DATA"):
        zoo.training_data(zoo.recipe("cnn_real"), config.PROFILES["smoke"])


def test_checkpoint_path_is_per_profile():
    a = zoo.checkpoint_path("cnn_sim", config.PROFILES["smoke"])
    b = zoo.checkpoint_path("cnn_sim", config.PROFILES["default"])
    assert a != b and a.name == "cnn_sim.pt" and a.parent.parent.name == "smoke"
    assert a.parent.name.startswith("sim-")
    assert zoo.checkpoint_path("cnn_real", config.PROFILES["smoke"]).parent.name == "smoke"


def test_ensure_trains_once_then_loads(tmp_path, monkeypatch):
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    tiny = dataclasses.replace(config.PROFILES["smoke"], name="tiny", pd_train_frames=12,
                               pd_test_frames=8, human_frames=8, seq_epochs=1, seq_batch=8,
                               stacked_input=(33, 100))
    first = zoo.ensure("cnn_lstm_stacked_sim", tiny, progress=False)
    path = zoo.checkpoint_path("cnn_lstm_stacked_sim", tiny)
    assert path.exists() and first.epochs_run == [1]
    again = zoo.ensure("cnn_lstm_stacked_sim", tiny, progress=False)
    assert again.epochs_run == [] and again.history == first.history
    logs = zoo.sim_test_logs(tiny, "both")
    assert {c for log in logs for c in log.camera} == {"left", "right"}


def test_test_sets_are_separate_recordings(real_root):
    from lib.study import protocol
    from lib.data.dataset import check_separate
    from lib.errors import DataError
    paths = protocol.real_paths(real_root)
    check_separate([paths["test"]], paths["train"])  # the protocol's folders pass
    with pytest.raises(DataError, match="separate recording"):
        check_separate([paths["train"][0]], paths["train"])


def test_lens_and_direction_ablation_recipes_change_one_thing_each():
    first, enriched = zoo.recipe("cnn_lstm_first_sim"), zoo.recipe("cnn_lstm_sim")
    left_both = zoo.recipe("cnn_lstm_left_both_ways_sim")
    both_ccw = zoo.recipe("cnn_lstm_both_lenses_ccw_sim")
    assert (left_both.camera, left_both.sets) == (first.camera, enriched.sets)
    assert (both_ccw.camera, both_ccw.sets) == (enriched.camera, first.sets)

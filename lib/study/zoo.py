"""The named models of the course: one training recipe each, trained once per profile.

Notebooks 02-04 obtain every model through :func:`ensure` — it trains the recipe when its
checkpoint is missing (or resumes an interrupted run) and otherwise loads it — so each notebook
runs on its own and none copies another's training code or numbers.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lib import cache, config
from lib.config import Profile, get_profile
from lib.data.dataset import check_separate
from lib.data.sources import load_logs
from lib.errors import ConfigError
from lib.learning.train import fit
from lib.study.recording import FAST_SETS, data_version, ensure_datasets, ensure_fast_sets


@dataclass(frozen=True)
class Recipe:
    """How one named model is trained."""

    model: str
    """Model name for lib.models.build_model: "cnn" | "cnn_lstm" | "cnn_node"."""
    data: str
    """"sim" (notebook 01's recorded sets) or "real" (the authors' folders)."""
    sets: tuple
    """Sim: set names of lib.study.recording.record_specs; real: "pd" and/or "human" training folders."""
    camera: str
    """Lenses used: "left" | "right" | "both"."""
    description: str
    """One line for tables and legends."""
    cfg: dict = field(default_factory=dict)
    """Model configuration beyond the profile's input size."""


REAL_FOLDERS = dict(zip(("pd", "human"), config.REAL_TRAIN_DIRS))
"""The real training folders by short name."""
_ENRICHED_SIM = ("pd_train", "human_ccw", "human_cw")
_BOTH_REAL = ("pd", "human")

RECIPES = {
    "cnn_sim": Recipe("cnn", "sim", ("pd_train",), "left", "CNN (ResNet-18), sim PD data, left lens"),
    "cnn_real": Recipe("cnn", "real", _BOTH_REAL, "both", "CNN (ResNet-18), real data"),
    "cnn_lstm_first_sim": Recipe("cnn_lstm", "sim", ("pd_train", "human_ccw"), "left",
                                 "CNN-LSTM, first data set (left lens, PD + human ccw)"),
    "cnn_lstm_sim": Recipe("cnn_lstm", "sim", _ENRICHED_SIM, "both",
                           "CNN-LSTM, enriched data set (both lenses, human both ways)"),
    "cnn_lstm_stacked_sim": Recipe("cnn_lstm", "sim", _ENRICHED_SIM, "both",
                                   "CNN-LSTM, authors' stacked image, enriched set",
                                   {"variant": "stacked"}),
    "cnn_lstm_t1_sim": Recipe("cnn_lstm", "sim", _ENRICHED_SIM, "both",
                              "CNN-LSTM, single frame (T = 1), enriched set", {"seq_len": 1}),
    "cnn_lstm_left_both_ways_sim": Recipe("cnn_lstm", "sim", _ENRICHED_SIM, "left",
                                          "CNN-LSTM, left lens, PD + human both ways"),
    "cnn_lstm_both_lenses_ccw_sim": Recipe("cnn_lstm", "sim", ("pd_train", "human_ccw"), "both",
                                           "CNN-LSTM, both lenses, PD + human ccw"),
    "cnn_lstm_first_real": Recipe("cnn_lstm", "real", ("pd",), "left",
                                  "CNN-LSTM, real PD folder, left lens only"),
    "cnn_lstm_real": Recipe("cnn_lstm", "real", _BOTH_REAL, "both", "CNN-LSTM, real data"),
    "cnn_lstm_fast_sim": Recipe("cnn_lstm", "sim", _ENRICHED_SIM + ("human_ccw_fast", "human_cw_fast"),
                                "both", "CNN-LSTM, enriched set + human laps at 1.2 m/s"),
    "cnn_node_euler_sim": Recipe("cnn_node", "sim", _ENRICHED_SIM, "both",
                                 "CNN-NODE (Euler), (a) stacked image, enriched set",
                                 {"method": "euler", "mode": "a"}),
    "cnn_node_rk4_sim": Recipe("cnn_node", "sim", _ENRICHED_SIM, "both",
                               "CNN-NODE (RK4), (a) stacked image, enriched set",
                               {"method": "rk4", "mode": "a"}),
    "cnn_node_euler_real": Recipe("cnn_node", "real", _BOTH_REAL, "both",
                                  "CNN-NODE (Euler), (a) stacked image, real data",
                                  {"method": "euler", "mode": "a"}),
    "cnn_node_rk4_real": Recipe("cnn_node", "real", _BOTH_REAL, "both",
                                "CNN-NODE (RK4), (a) stacked image, real data",
                                {"method": "rk4", "mode": "a"}),
    "cnn_node_b_rk4_sim": Recipe("cnn_node", "sim", _ENRICHED_SIM, "both",
                                 "CNN-NODE (RK4), (b) ODE-RNN over 3 frames, enriched set",
                                 {"method": "rk4", "mode": "b"}),
    "cnn_node_b_rk4_real": Recipe("cnn_node", "real", _BOTH_REAL, "both",
                                  "CNN-NODE (RK4), (b) ODE-RNN over 3 frames, real data",
                                  {"method": "rk4", "mode": "b"}),
}
"""Every named model of the notebooks."""


def checkpoint_path(key: str, profile: Profile | None = None, seed: int | None = None) -> Path:
    """Where the model ``key`` of ``profile`` is kept: runs/<profile>/<key>.pt.

    Models trained on simulated data go under runs/<profile>/sim-<data version>/, so that
    re-recorded data sets (another simulator or controller) train new models. A ``seed`` other
    than the profile's goes to ``<key>-seed<seed>.pt`` (the profile's seed is the main model).
    """
    profile = profile or get_profile()
    folder = config.runs_dir() / profile.name
    if recipe(key).data == "sim":
        folder = folder / f"sim-{data_version(profile)}"
    tag = "" if seed is None or seed == profile.seed else f"-seed{int(seed)}"
    return folder / f"{key}{tag}.pt"


def recipe(key: str) -> Recipe:
    """The recipe called ``key`` (ConfigError listing the names otherwise)."""
    try:
        return RECIPES[key]
    except KeyError:
        raise ConfigError(f"unknown model {key!r}; choose one of {', '.join(RECIPES)}") from None


def training_data(r: Recipe, profile: Profile, real_root: Path | None = None,
                  camera: str | None = None) -> list:
    """The training logs (sim DriveLogs, with the recipe's lenses or ``camera``) or folders (real paths) of a recipe."""
    if r.data == "sim":
        sets = ensure_datasets(profile)
        if set(r.sets) & set(FAST_SETS):
            sets = {**sets, **ensure_fast_sets(profile)}
        return load_logs([p for name in r.sets for p in sets[name]], camera or r.camera)
    root = real_root or config.real_data_root()
    if root is None:
        raise ConfigError("this model trains on the real data: set RACECAR_REAL_DATA")
    return [Path(root) / REAL_FOLDERS[name] for name in r.sets]


def ensure(key: str, profile: Profile | None = None, real_root: Path | None = None,
           progress: bool = True, seed: int | None = None):
    """Train (or load, or resume) the model ``key`` (with ``seed``, default the profile's);
    returns lib.learning.train's TrainResult."""
    profile = profile or get_profile()
    r = recipe(key)
    data = training_data(r, profile, real_root)
    result = fit(r.model, dict(r.cfg), data, profile, checkpoint_path(key, profile, seed),
                 camera=r.camera, progress=progress, seed=seed)
    cache.count("models", hit=not result.epochs_run)   # trained (or resumed) now, or loaded
    return result


def sim_test_logs(profile: Profile | None = None, camera: str = "left") -> list:
    """The simulated test set (notebook 01's separate PD run) with the lenses ``camera`` asks for."""
    sets = ensure_datasets(profile or get_profile())
    check_separate(sets["pd_test"], [p for name in _ENRICHED_SIM for p in sets[name]])
    return load_logs(sets["pd_test"], camera)

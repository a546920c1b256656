"""Profiles, the paper's constants, the one seeding helper and the torch thread count.

Every number of the paper lives here once (their sources in docs/REFERENCE.md); every size that
changes between the three run profiles (``smoke``, ``default``, ``paper``) is one field of
:class:`Profile`. Select a profile with ``RACECAR_PROFILE`` or :func:`get_profile`.
"""
from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import random
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lib.errors import ConfigError

# --------------------------------------------------------------------------------------------
# Paths
# --------------------------------------------------------------------------------------------
ROOT = Path(__file__).resolve().parent.parent
"""The repository root."""
WORKDIR_ENV = "RACECAR_WORKDIR"
"""Environment variable naming the folder that holds data/, runs/ and reports/ (default: ROOT)."""


def work_dir() -> Path:
    """Where generated files go: ``$RACECAR_WORKDIR``, or the repository root when it is unset."""
    value = os.environ.get(WORKDIR_ENV, "").strip()
    return Path(value).expanduser().resolve() if value else ROOT


def data_dir() -> Path:
    """Generated data sets: ``<work dir>/data`` (git-ignored)."""
    return work_dir() / "data"


def runs_dir() -> Path:
    """Checkpoints, their caches and cached closed-loop runs: ``<work dir>/runs`` (git-ignored)."""
    return work_dir() / "runs"


def reports_dir(profile: str | None = None) -> Path:
    """Figures and tables written by the notebooks: ``<work dir>/reports/<profile>`` (git-ignored),
    one folder per profile, so a smoke run never overwrites the main job's figures; ``profile``
    defaults to the active one (:func:`get_profile`)."""
    return work_dir() / "reports" / (profile or get_profile().name)

# --------------------------------------------------------------------------------------------
# The car and its sensors (MIT Racecar)
# --------------------------------------------------------------------------------------------
FRAME_W = 640
"""ZED frame width, pixels."""
FRAME_H = 360
"""ZED frame height, pixels."""
CONTROL_HZ = 25.0
"""Camera and control rate, Hz."""
DT = 1.0 / CONTROL_HZ
"""Control period, s (0.04)."""
STEER_LIMIT = 0.34
"""Steering limit, rad (symmetric)."""
WHEELBASE = 0.325
"""Wheelbase of the 1/10 chassis, m."""
ZED_BASELINE = 0.12
"""Distance between the ZED's two lenses, m."""
SPEED_LOW = 0.6
"""Data-collection speed, m/s."""
SPEED_HIGH = 1.2
"""The paper's high test speed, m/s."""
SPEEDS = (SPEED_LOW, SPEED_HIGH)
"""Both test speeds, m/s."""

# --------------------------------------------------------------------------------------------
# The authors' PD line follower (line_follower.py)
# --------------------------------------------------------------------------------------------
ROI_ROWS = (200, 360)
"""Region of interest of the 640x360 frame, rows [start, stop)."""
HSV_LOWER = (154, 60, 0)
"""Lower HSV bound of the red tape (OpenCV hue 0-180)."""
HSV_UPPER = (180, 255, 255)
"""Upper HSV bound of the red tape."""
MORPH_KERNEL = 6
"""Side of the square MORPH_CLOSE kernel, pixels."""
BLUR_KERNEL = 5
"""Side of the Gaussian blur kernel, pixels."""
BINARY_THRESHOLD = 10
"""Binary threshold after the blur."""
KP = 0.1
"""Proportional gain, degrees of steering per pixel of error."""
KD = 0.2
"""Derivative gain, degrees per pixel of error change per sample (the code's dt = 1)."""
PAPER_TS = DT
"""The sample time the paper divides the derivative by (Ts = 0.04 s); the code does not."""
PD_LATENCY_MS = 30.0
"""Modelled processing latency of the PD on the Jetson TX2, ms: ZED grab and rectification plus
the OpenCV pipeline in Python take about 20-40 ms on a TX2, so under one 40 ms frame period."""
ACTUATION_MS = 20.0
"""Modelled actuation delay (ROS message, VESC, servo PWM), ms, for every controller."""
POLICY_ENGINE = "onnxruntime"
"""How a learned controller runs its network in the closed loop (lib.control.policy.ENGINES):
onnxruntime, ≈ 3x faster than eager torch for the ResNet-18 at batch 1 on one thread, as a car's
deployment would export it (the paper's TensorRT step starts from ONNX)."""

# --------------------------------------------------------------------------------------------
# Recorded data
# --------------------------------------------------------------------------------------------
REAL_CROP_ROWS = (180, 360)
"""Rows of the 640x360 frame kept in the real data set, [start, stop)."""
REAL_SIZE = 224
"""Side of the real data set's square frames, pixels."""
PILOTNET_HW = (66, 200)
"""PilotNet input (height, width), pixels."""
SEQ_LEN = 3
"""Frames per sequence for CNN-LSTM and CNN-NODE: X(k-2), X(k-1), X(k)."""
SEQ_MAX_GAP = 2.5
"""A gap longer than this many nominal frame periods breaks a sequence."""
BRIGHTNESS_DELTA = 40
"""Brightness shift of the x3 augmentation (original, +delta, -delta), grey levels."""

# --------------------------------------------------------------------------------------------
# Topics (docs/REFERENCE.md (topics))
# --------------------------------------------------------------------------------------------
TOPIC_LEFT = "/zed/zed_node/left/image_rect_color"
"""Left lens image topic."""
TOPIC_RIGHT = "/zed/zed_node/right/image_rect_color"
"""Right lens image topic."""
TOPIC_STEER = "/ackermann_cmd_mux/input/navigation"
"""Steering command topic (AckermannDriveStamped)."""
TOPIC_ODOM = "/odom"
"""Ground-truth odometry topic (simulator only)."""

# --------------------------------------------------------------------------------------------
# The paper's results (Table I, test MSE in rad^2) and reference points on the real test folder
# --------------------------------------------------------------------------------------------
TABLE_I = {"CNN": 0.003157, "CNN-LSTM": 0.001611, "CNN-NODE": 0.001735}
"""The paper's Table I, test MSE, rad^2."""
PAPER_CNN_WITHIN_5DEG = 90.52
"""The paper's CNN: % of test predictions within 5 degrees."""
REAL_CONSTANT_MSE = 0.0160
"""Real test folder: MSE of predicting the training mean (README of racecar-real)."""
REAL_PREVIOUS_LABEL_MSE = 0.0032
"""Real test folder: MSE of copying the previous true label (an oracle)."""

# --------------------------------------------------------------------------------------------
# Real data folders (relative to RACECAR_REAL_DATA)
# --------------------------------------------------------------------------------------------
REAL_TRAIN_DIRS = ("cnn-lstm/data/train/data_02_15_14_37_04_controller",
                   "cnn-lstm/data/train/data_02_22_16_13_33_hidayet")
"""Training folders of the real-data protocol (PD run, human run)."""
REAL_TEST_DIR = "cnn-lstm/data/test/data_02_15_14_37_04_test_controller"
"""Test folder of the real-data protocol."""
REAL_CROSSDAY_DIR = "cnn/data/resized_data_10_31_14_12"
"""Folder recorded months earlier, used as a cross-day check."""


def real_data_root() -> Path | None:
    """The folder in ``RACECAR_REAL_DATA``, or None when the variable is unset or empty."""
    value = os.environ.get("RACECAR_REAL_DATA", "").strip()
    if not value:
        return None
    path = Path(value).expanduser()
    if not path.is_dir():
        raise ConfigError(f"RACECAR_REAL_DATA={value}: not a folder")
    return path.resolve()


# --------------------------------------------------------------------------------------------
# Profiles
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Profile:
    """Every size that differs between the smoke, default and paper runs."""

    name: str
    """Profile name."""
    seed: int = 0
    """Master seed of every notebook and command."""
    # --- recorded simulated data ---
    pd_train_frames: int = 2000
    """Frames of PD driving in the training set (per camera)."""
    pd_test_frames: int = 1000
    """Frames of PD driving in the test set, from a separate run (per camera)."""
    human_frames: int = 2000
    """Frames of human-like driving per direction (per camera)."""
    # --- closed loop ---
    laps: int = 10
    """Laps asked of every closed-loop run."""
    starts: tuple = (0.0, 0.25, 0.5, 0.75)
    """Starting points, as fractions of the track's arc length."""
    lightings: tuple = ("constant", "varied")
    """Lighting conditions of the closed-loop grid."""
    sweep_gains: tuple = (0.01, 0.03, 0.1, 0.3, 1.0)
    """Values of Kp and Kd in the gain sweep (the paper searched 0.01-10)."""
    sweep_laps: int = 3
    """Laps asked of each gain-sweep run."""
    model_lightings: tuple = ("constant", "varied")
    """Lighting conditions of the learned controllers' closed-loop grids (inference is costly)."""
    # --- training ---
    lr: float = 1e-3
    """Adam learning rate."""
    cnn_epochs: int = 15
    """ResNet-18 epochs."""
    cnn_batch: int = 128
    """ResNet-18 mini-batch."""
    cnn_input: int = 224
    """ResNet-18 input side, pixels."""
    seq_epochs: int = 100
    """CNN-LSTM and CNN-NODE epochs."""
    seq_batch: int = 256
    """CNN-LSTM and CNN-NODE mini-batch."""
    seq_input: tuple = PILOTNET_HW
    """PilotNet input (height, width), pixels."""
    stacked_input: tuple = PILOTNET_HW
    """Per-frame (height, width) of the authors' vertically stacked variant."""
    real_max_frames: int = 0
    """Cap on real frames per folder and camera (0 = all)."""
    threads: int = 2
    """torch threads for training."""
    # --- recipe levers (issue 14; lib.learning.levers, lib.study.recipe_study) ---
    lr_schedule: str = "constant"
    """Learning-rate schedule per step: "constant" | "cosine" | "onecycle"."""
    weight_decay: float = 0.0
    """Decoupled weight decay (AdamW) when > 0; 0 = the paper's Adam."""
    patience: int = 0
    """Early stopping: epochs without a better validation loss before training stops (0 = off)."""
    label_zscore: bool = True
    """Train the output layer on z-scored labels (lib.learning.levers.LabelUnits; the scale is
    folded back into a plain Linear in the saved checkpoint). The recipe study's one lever that
    lowered every model's validation MSE (docs/studies/recipe_study.json); False = the paper's
    loss on radians."""
    seq_augment: bool = False
    """Whether the sequence models get the photometric augmentation too (the CNN always does)."""
    jitter: tuple = (0.0, 0.0, 0.0)
    """Photometric jitter beyond the x3 brightness: (brightness +- grey levels, contrast +-,
    colour gain +-), drawn per sample and epoch."""
    val_split: str = "random"
    """Validation split of fit: "random" (seeded 85/15 by sample) or "time" (the last 15 % of
    each run's time)."""
    # --- DAgger and DART (lib.study.dagger) ---
    dagger_iterations: int = 6
    """DAgger iterations, iteration 0 (behaviour cloning on pd_train) included. Cost, measured with
    cnn_lstm in the default profile (3 iterations; 8 rollouts of 5 s = 1000 frames each; 3 epochs
    per retrain; 8 closed-loop runs of 2 laps) on the shared 2-core machine at load 6-8 from
    other jobs: iteration 1 took 5.4 min wall (rollouts 22 s, retraining on 1900 frames 248 s,
    evaluation 56 s); the whole run 31 min wall but 10.8 CPU-min (user + sys), i.e. about
    6-11 min on two otherwise idle cores; retraining grows with the aggregate."""
    dagger_rollout_s: float = 20.0
    """Simulated seconds of each DAgger (and DART) rollout, s."""
    dagger_speeds: tuple = SPEEDS
    """Speeds of the rollouts, m/s (x dagger_starts x both directions x the tracks)."""
    dagger_starts: tuple = (0.0, 0.25, 0.5, 0.75)
    """Starting points of the rollouts, fractions of the arc length."""
    dagger_epochs: int = 0
    """Epochs of each DAgger retrain (0 = the model's profile epochs, cnn_epochs or seq_epochs)."""
    dagger_random_tracks: int = 2
    """Random tracks (lib.sim.trackgen) driven besides the paper track in the rollouts."""
    dagger_beta0: float = 1.0
    """Expert share of the mixture: beta_i = dagger_beta0 * dagger_beta_decay ** i (i >= 1)."""
    dagger_beta_decay: float = 0.5
    """Decay of the expert share per iteration."""
    dagger_eval_laps: int = 10
    """Laps of each closed-loop evaluation run of a DAgger iteration (0.6 and 1.2 m/s)."""
    dart_noise_rad: float = 0.05
    """Std of DART's Gaussian noise on the PD's executed command, rad (~2.9 degrees)."""
    unseen_laps: int = 3
    """Laps of each generalisation run on tracks no model trained on (notebook 05)."""
    unseen_random_tracks: int = 1
    """Random tracks (seeds of their own) in notebook 05's generalisation test, besides oval and kidney."""


PROFILES = {
    "smoke": Profile(
        name="smoke", pd_train_frames=120, pd_test_frames=60, human_frames=60,
        laps=1, starts=(0.0,), lightings=("constant",), sweep_gains=(0.03, 0.1), sweep_laps=1,
        model_lightings=("constant",),
        cnn_epochs=1, cnn_batch=32, cnn_input=64, seq_epochs=1, seq_batch=64,
        stacked_input=(33, 100), real_max_frames=60,
        dagger_iterations=2, dagger_rollout_s=1.0, dagger_speeds=(SPEED_LOW,), dagger_starts=(0.0,),
        dagger_random_tracks=0, dagger_eval_laps=1, unseen_laps=1, unseen_random_tracks=0),
    "default": Profile(
        name="default", pd_train_frames=900, pd_test_frames=600, human_frames=900,
        laps=10, starts=(0.0, 0.5), lightings=("constant", "varied"),
        sweep_gains=(0.03, 0.1, 0.3, 1.0), sweep_laps=2, model_lightings=("constant",),
        cnn_epochs=4, cnn_batch=64, cnn_input=64, seq_epochs=7, seq_batch=64,
        stacked_input=(33, 100), real_max_frames=0,
        dagger_iterations=3, dagger_rollout_s=5.0, dagger_starts=(0.0,), dagger_random_tracks=1,
        dagger_epochs=3, dagger_eval_laps=2),
    "paper": Profile(name="paper", label_zscore=False),
}
"""The three profiles by name."""


def get_profile(name: str | None = None) -> Profile:
    """The profile called ``name``, else ``RACECAR_PROFILE``, else ``default``."""
    name = name or os.environ.get("RACECAR_PROFILE", "").strip() or "default"
    try:
        return PROFILES[name]
    except KeyError:
        raise ConfigError(f"unknown profile {name!r}; choose one of {', '.join(PROFILES)}") from None


def set_profile(name: str | None = None) -> Profile:
    """Make ``name`` (else ``RACECAR_PROFILE``, else ``default``) the profile of this process and
    of every process it starts, and return it.

    A notebook's parameters cell decides for the whole notebook through this: every lib function
    that falls back to :func:`get_profile` — and every worker a closed-loop grid spawns — then
    sees the same profile (``papermill -p PROFILE smoke`` runs everything in the smoke profile).
    """
    profile = get_profile(name)
    os.environ["RACECAR_PROFILE"] = profile.name
    return profile


def profile_dict(profile: Profile) -> dict:
    """The profile as a plain dict (for checkpoints and JSON)."""
    return dataclasses.asdict(profile)


# --------------------------------------------------------------------------------------------
# Seeding
# --------------------------------------------------------------------------------------------
def seed_everything(seed: int) -> np.random.Generator:
    """Seed python, numpy and torch with ``seed``; return a numpy Generator seeded alike."""
    import torch

    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


def make_rng(seed: int, *keys: int | str) -> np.random.Generator:
    """An independent numpy Generator for ``(seed, *keys)``: the same keys give the same stream.

    String keys are hashed stably (not with python's salted ``hash``), so ``make_rng(0, "lighting")``
    is the same in every process.
    """
    words = [int(seed) & 0xFFFFFFFFFFFFFFFF]
    for key in keys:
        if isinstance(key, str):
            words.extend(key.encode())
            words.append(0x10000 + len(key))
        else:
            words.append(int(key) & 0xFFFFFFFF)
    return np.random.default_rng(np.random.SeedSequence(words))


def torch_generator(seed: int, *keys: int | str):
    """A torch.Generator seeded from :func:`make_rng` with the same keys."""
    import torch

    g = torch.Generator()
    g.manual_seed(int(make_rng(seed, *keys).integers(0, 2**62)))
    return g


@contextlib.contextmanager
def torch_threads(n: int):
    """Run the block with ``n`` torch threads (at least 1), restoring the count afterwards."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(max(1, int(n)))
    try:
        yield
    finally:
        torch.set_num_threads(before)


def deg(rad: float) -> float:
    """Radians to degrees."""
    return rad * 180.0 / math.pi

"""The tape-ahead study: the tape's curvature from one crop, the labels' regression on it, the
floor speed, and the car-change probe."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from lib import config
from lib.errors import ConfigError
from lib.sim import car as carmod
from lib.sim.camera import CAM_X, camera_for
from lib.sim.car import Car
from lib.sim.track import load_track
from lib.study import tape_ahead as ta
from lib.study.format_study import real_format


def _crop(track, s: float, yaw_error: float = 0.0) -> np.ndarray:
    x, y, yaw = track.pose(s)
    return real_format(camera_for(track).render(x, y, yaw + yaw_error, "left")[None])[0]


def _true_kappa(track, s: float) -> float:
    """The track's mean curvature over the fitted stretch ahead of the lens."""
    return float(np.mean([track.curvature(s + CAM_X + d) for d in np.linspace(*ta.FIT_RANGE_M, 14)]))


def test_tape_path_tells_straights_from_bends_with_the_right_sign():
    trk = load_track("paper")
    rng = np.random.default_rng(0)
    straight, bend = [], []
    for s in np.linspace(0.0, trk.length, 40, endpoint=False):
        true = _true_kappa(trk, s)
        p = ta.tape_path(_crop(trk, s, rng.uniform(-0.1, 0.1)))
        assert p is not None and ta.FIT_RANGE_M[0] <= p["x_max_m"] <= ta.FIT_RANGE_M[1]
        if abs(true) < 0.02:
            straight.append(p["kappa"])
        elif abs(true) > 0.5:
            bend.append(p["kappa"] / true)
    assert len(straight) >= 5 and len(bend) >= 10
    assert np.max(np.abs(straight)) < ta.STRAIGHT_KAPPA
    # the right sign on every bend, and the parabola's known overestimate of 1/R (docstring)
    assert np.min(bend) > 0 and 1.0 < np.median(bend) < 2.0


def test_tape_path_rejects_bad_crops_and_finds_no_tape_on_a_grey_floor():
    with pytest.raises(ConfigError, match="crop"):
        ta.tape_path(np.zeros((360, 640, 3), np.uint8))
    assert ta.tape_path(np.full((config.REAL_SIZE, config.REAL_SIZE, 3), 128, np.uint8)) is None


def test_follow_stats_recovers_a_known_lag_intercept_and_slope(monkeypatch):
    t = np.arange(400) * 0.04
    kappa = 0.8 * np.sin(2 * math.pi * t / 6.0)
    lab = 0.05 + 0.2 * np.interp(t - 0.6, t, kappa)          # the label follows the tape 0.6 s late
    paths = iter([{"kappa": float(k), "x_max_m": 1.5, "points": 20} for k in kappa])
    monkeypatch.setattr(ta, "tape_path", lambda crop, geometry=None: next(paths))
    out = ta.follow_stats(np.zeros((400, 1)), lab, t)
    assert out["lag_s"] == pytest.approx(0.6) and out["r"] > 0.999
    assert out["intercept_rad"] == pytest.approx(0.05, abs=2e-3) and out["slope"] == pytest.approx(0.2, rel=0.02)
    assert out["traced"] == 1.0 and 0.0 < out["straight_share"] < 0.3


def test_follow_stats_rejects_bad_series():
    with pytest.raises(ConfigError, match="as many"):
        ta.follow_stats(np.zeros((20, 1)), np.zeros(19), np.arange(20) * 0.04)
    with pytest.raises(ConfigError, match="time order"):
        ta.follow_stats(np.zeros((20, 1)), np.zeros(20), np.arange(20)[::-1] * 0.04)


def test_floor_speed_reads_the_simulated_speed():
    """Frames rendered 0.024 m apart along the straight at 40 ms: 0.6 m/s."""
    trk = load_track("paper")
    crops = np.stack([_crop(trk, 0.5 + 0.024 * k) for k in range(8)])
    v = ta.floor_speed(crops, np.arange(8) * 0.04)
    assert len(v) == 7 and 0.5 < np.median(v) < 0.7
    assert ta.floor_speed(crops, np.arange(8) * 0.1).size == 0         # every pair too far apart
    with pytest.raises(ConfigError, match="one stamp each"):
        ta.floor_speed(crops, np.arange(7) * 0.04)


def _yaw_rate(command: float, steps: int = 400) -> float:
    car = Car(0.0, 0.0, 0.0, 0.6)
    car.command(command)
    for _ in range(steps):
        car.step()
    return car.velocity_body()[2]


def test_car_changes_offsets_the_wheels_and_restores_the_car():
    saved = (carmod.C_FRONT, carmod.C_REAR, carmod.SERVO_TAU, carmod.SERVO_RATE, Car.step)
    with ta.car_changes(offset_rad=0.1, stiffness_scale=0.5, servo_tau_s=0.1, servo_rate=2.0):
        assert abs(_yaw_rate(0.1)) < 1e-6            # the command that drives straight is the offset
        assert _yaw_rate(0.0) < -0.05                 # a zero command turns right
        assert carmod.C_FRONT == saved[0] * 0.5 and carmod.SERVO_TAU == 0.1 and carmod.SERVO_RATE == 2.0
    assert (carmod.C_FRONT, carmod.C_REAR, carmod.SERVO_TAU, carmod.SERVO_RATE, Car.step) == saved
    assert abs(_yaw_rate(0.0)) < 1e-9
    with pytest.raises(RuntimeError), ta.car_changes(offset_rad=0.05):
        raise RuntimeError("inside")
    assert Car.step is saved[4]


def test_car_changes_rejects_values_out_of_range():
    with pytest.raises(ConfigError, match="offset_rad"):
        with ta.car_changes(offset_rad=0.5):
            pass
    with pytest.raises(ConfigError, match="servo_rate"):
        with ta.car_changes(servo_rate=float("nan")):
            pass
    with pytest.raises(ConfigError, match="wander_rad"):
        with ta.car_changes(wander_rad="much"):
            pass


def test_cli_bad_frames_is_one_line(capsys):
    assert ta._cli(["--frames", "10"]) == 2
    assert capsys.readouterr().err.strip().count("\n") == 0


def test_wheel_wander_is_seeded_and_moves_the_car():
    def heading(wander, seed=0):
        with ta.car_changes(wander_rad=wander, wander_tau_s=0.5, seed=seed):
            car = Car(0.0, 0.0, 0.0, 0.6)
            for _ in range(400):
                car.step()
        return car.pose()[2]
    assert heading(0.0) == 0.0
    assert heading(0.1) == heading(0.1) != 0.0          # the same seed drives the same way
    assert heading(0.1) != heading(0.1, seed=1)


def test_detector_top_moves_the_roi_and_restores_it():
    saved = config.ROI_ROWS
    with ta.detector_top(288):
        assert config.ROI_ROWS == (288, saved[1])
    assert config.ROI_ROWS == saved
    with ta.detector_top(None):
        assert config.ROI_ROWS == saved
    with pytest.raises(ConfigError, match="top row"):
        with ta.detector_top(100):
            pass


def test_the_committed_study_loads_and_draws(tmp_path):
    study = ta.load_export()
    assert study["command"].startswith("python -m lib.study.tape_ahead") and study["profile"]
    rows = ta.table(study["rows"])
    assert len(rows) == len(study["rows"]) and "r (label ~ κ)" in rows[0]
    from lib.study import plots
    ax = plots.tape_ahead(study["rows"]).axes[0]
    assert "rad" in ax.get_ylabel() and ax.get_xlabel() and len(ax.lines) >= len(rows)
    bad = tmp_path / "study.json"
    bad.write_text('{"rows": [{"source": "x"}]}')
    from lib.errors import DataError
    with pytest.raises(DataError, match="malformed"):
        ta.load_export(bad)


def test_pitched_camera_undo():
    undo = ta.pitched(4.57)
    assert undo.geometry.pitch == pytest.approx(math.radians(4.57))
    assert undo.geometry.horizon_row("left") == pytest.approx(152.0, abs=0.1)
    with pytest.raises(ConfigError, match="pitch"):
        ta.pitched(-1.0)


def test_set_rows_measure_the_recorded_sets(monkeypatch):
    """set_rows reads each set's first bag (left lens) through the real files' format."""
    import lib.study.recording as recording
    from lib.data.log import DriveLog
    trk = load_track("paper")
    frames = []
    for k in range(30):
        x, y, yaw = trk.pose(0.5 + 0.3 * k)
        frames.append(camera_for(trk).render(x, y, yaw, "left"))
    log = DriveLog(images=np.stack(frames), steering=np.linspace(0, 0.2, 30),
                   stamps_ns=(np.arange(30) * 40_000_000).astype(np.int64), camera=np.array(["left"] * 30),
                   source=Path("bag"))
    monkeypatch.setattr(recording, "ensure_datasets", lambda profile: {"pd_train": ["bag"]})
    monkeypatch.setattr(ta, "load_logs", lambda paths, camera: [log])
    rows = ta.set_rows(config.PROFILES["smoke"], names=("pd_train",))
    assert len(rows) == 1 and rows[0]["source"] == "sim pd_train (recorded set)" and rows[0]["frames"] == 30
    assert rows[0]["traced"] > 0.9 and np.isfinite(rows[0]["r"])

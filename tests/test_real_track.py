"""The real-track study: the lap time and the layout come back from series made from a known track
(with the floor yaw's scale error and noise), the speed at full lock is the yaw rate times the
car's smallest radius, the reconstructed track is one the simulator accepts, bad input gets one
line, and the committed study is complete."""
from __future__ import annotations

import math

import numpy as np
import pytest

from lib import config
from lib.errors import ConfigError, DataError
from lib.sim.track import CAR_MIN_RADIUS, MIN_RADIUS, load_track, track_from_dict
from lib.study import real_track as rt

SPEED = config.SPEED_LOW


def _drive(track: str = "paper", laps: float = 2.5, yaw_scale: float = 0.85, noise: float = 0.05,
           dt: float = 0.045, seed: int = 0):
    """Stamps, a label that repeats with the lap (its curvature times the wheelbase) and a
    floor-yaw rate read ``yaw_scale`` of the truth plus white noise, for a car at 0.6 m/s on
    ``track``."""
    trk = load_track(track)
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, laps * trk.length / SPEED, dt)
    kappa = np.interp((t * SPEED) % trk.length, trk.s, trk.curvatures)
    labels = np.clip(config.WHEELBASE * kappa, -0.34, 0.34) + rng.normal(0, 0.01, len(t))
    w = yaw_scale * SPEED * kappa + rng.normal(0, noise, len(t))
    return trk, t, labels, w


def test_lap_time_and_layout_come_back_from_a_known_track():
    trk, t, labels, w = _drive()
    period = rt.lap_period(t, labels, lo_s=10.0, hi_s=45.0)
    assert period["period_s"] == pytest.approx(trk.length / SPEED, abs=0.1)
    assert period["r"] > 0.9
    laps = rt.lap_profiles(t, w, period["period_s"])
    assert len(laps) == 2
    for lap in laps:
        assert lap["scale"] == pytest.approx(1 / 0.85, rel=0.03)      # one turn per lap
        assert lap["closure_m"] < 0.05 * trk.length
    truth = rt.track_profile(trk)
    lap = laps[0]
    # the lap starts where the series starts: on the track's own start
    assert np.corrcoef(lap["kappa"], truth)[0, 1] > 0.95
    run = {"lap_s": period["period_s"], "laps": laps, "speed_m_s": SPEED}
    rec = track_from_dict(rt.reconstruct(run, "check"), "check")
    assert rec.length == pytest.approx(trk.length, rel=0.03)
    assert rec.min_radius >= MIN_RADIUS
    assert np.corrcoef(rt.track_profile(rec), truth)[0, 1] > 0.9


def test_a_half_lap_repeat_is_refused():
    # the oval repeats every half lap: its labels' best lag is half a lap, which turns half a turn
    trk, t, labels, w = _drive("oval")
    period = rt.lap_period(t, labels, lo_s=10.0, hi_s=40.0)
    assert period["period_s"] == pytest.approx(trk.length / SPEED / 2, abs=0.2)
    with pytest.raises(ConfigError, match="not once"):
        rt.lap_profiles(t, w, period["period_s"])


def test_a_clockwise_lap_turns_once_the_other_way():
    trk, t, labels, w = _drive()
    laps = rt.lap_profiles(t, -w, trk.length / SPEED)
    assert all(lap["scale"] > 0 for lap in laps)
    assert all(lap["yaw_deg"] < -300 for lap in laps)
    assert np.mean(laps[0]["kappa"]) < 0


def test_a_tight_profile_is_capped_until_the_simulator_accepts_it():
    # a lap that is a 0.8 m circle for half its length: tighter than the car can turn
    n = rt.PROFILE_POINTS
    kappa = np.where(np.arange(n) < n // 2, 1 / 0.8, 0.2)
    run = {"lap_s": 14.0, "speed_m_s": SPEED, "laps": [{"kappa": kappa}]}
    doc = rt.reconstruct(run, "tight")
    assert doc["design"]["max_curvature_1_m"] < rt.MAX_CURVATURE
    assert track_from_dict(doc, "tight").min_radius >= MIN_RADIUS


def test_the_speed_at_full_lock_is_the_yaw_rate_times_the_smallest_radius():
    t = np.arange(0.0, 20.0, 0.04)
    labels = np.where((t > 5) & (t < 9), 0.34, 0.05)
    w = np.where((t > 5.2) & (t < 9.2), 0.8 * 0.55 / CAR_MIN_RADIUS, 0.1)   # read 0.8 of the truth
    assert rt.full_lock_speed(t, w, t, labels, scale=1 / 0.8) == pytest.approx(0.55, rel=0.01)
    assert math.isnan(rt.full_lock_speed(t, w, t, np.full_like(t, 0.1), scale=1.25))


def test_centreline_closes_and_turns_once():
    kappa = np.full(rt.PROFILE_POINTS, 2 * math.pi / 10.0)       # a 10 m circle
    xy = rt.centreline(kappa, 10.0)
    step = np.linalg.norm(np.diff(np.vstack([xy, xy[:1]]), axis=0), axis=1)
    assert step.sum() == pytest.approx(10.0, rel=0.01)
    assert np.ptp(step) < 0.01
    r = np.linalg.norm(xy - xy.mean(axis=0), axis=1)
    assert r == pytest.approx(np.full(len(r), 10.0 / (2 * math.pi)), rel=0.02)


@pytest.mark.parametrize("stamps, labels, message", [
    (np.arange(0, 15, 0.04), np.zeros(375), "too short"),
    (np.r_[np.arange(0, 30, 0.04), 5.0], np.zeros(751), "strictly increasing"),
    (np.arange(2) * 0.04, np.zeros(2), "at least 3"),
])
def test_bad_series_get_one_line(stamps, labels, message):
    with pytest.raises(ConfigError, match=message):
        rt.lap_period(stamps, labels)


def test_bad_lap_time_and_no_whole_lap_are_refused():
    t = np.arange(0, 12, 0.04)
    with pytest.raises(ConfigError, match="must be positive"):
        rt.lap_profiles(t, np.ones_like(t), 0.0)
    with pytest.raises(ConfigError, match="no whole lap"):
        rt.lap_profiles(t, np.ones_like(t), 19.0)


def test_cli_needs_the_real_data(monkeypatch, capsys):
    monkeypatch.delenv("RACECAR_REAL_DATA", raising=False)
    assert rt._cli([]) == 2
    err = capsys.readouterr().err.strip()
    assert "RACECAR_REAL_DATA" in err and "\n" not in err
    assert rt._cli(["--frames", "-3"]) == 2


def test_committed_study_is_complete(tmp_path):
    doc = rt.load_export()
    names = [r["source"] for r in doc["rows"]]
    assert names[:2] == ["real PD run", "real person run"]
    assert {"sim paper track", "reconstructed track"} <= set(names)
    rec = track_from_dict(doc["track"], "committed")
    assert rec.min_radius >= MIN_RADIUS
    assert len(doc["profiles"]["real PD run"]) >= 2
    for row in doc["rows"][:2]:
        assert 10.0 < row["lap_s"] < 30.0 and row["laps"] >= 1
    path = rt.track_file(doc["track"], tmp_path)
    assert load_track(str(path)).length == pytest.approx(rec.length)
    assert rt.track_file(doc["track"], tmp_path) == path           # unchanged: not written again
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    with pytest.raises(DataError, match="no study rows"):
        rt.load_export(bad)
    bad.write_text('{"rows": [{"source": "x", "lap_s": 19.0}]}')
    with pytest.raises(DataError, match="not a real-track study"):
        rt.load_export(bad)

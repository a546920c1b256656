"""lib.study.goals: Table I's goals beside the measured scores, met or missed."""
from __future__ import annotations

from pathlib import Path

from lib import config
from lib.study import goals, protocol


def test_goal_rows_say_met_or_missed(monkeypatch):
    scores = {("cnn.pt", "test-both"): {"mse": 2.5e-3, "within_5deg": 96.0},
              ("cnn.pt", "crossday"): {"mse": 4.0e-3, "within_5deg": 90.0},
              ("lstm.pt", "test-both"): {"mse": 1.40e-3, "within_5deg": 95.0},
              ("lstm.pt", "crossday"): {"mse": 3.0e-3, "within_5deg": 90.0},
              ("b.pt", "test-both"): {"mse": 2.0e-3, "within_5deg": 93.0},
              ("b.pt", "crossday"): {"mse": 3.0e-3, "within_5deg": 90.0}}
    seen = []

    def fake(path, data, key, camera, cap):
        seen.append((key, camera))
        return scores[(Path(path).name, key)]

    monkeypatch.setattr(protocol, "evaluate_cached", fake)
    monkeypatch.setattr(protocol, "real_paths", lambda root: {"test": "t", "crossday": "c"})
    entries = [("CNN", Path("cnn.pt"), 3.157e-3), ("CNN-LSTM", Path("lstm.pt"), 1.611e-3),
               ("CNN-NODE (RK4, (b) ODE-RNN)", Path("b.pt"), None)]
    rows = goals.table_i_goals(entries, Path("root"), config.PROFILES["smoke"])
    cnn, lstm, b = rows
    assert cnn["test goal"] == "met" and cnn["other-day goal"] == "met"      # 2.5e-3 <= 2.8e-3, 96 >= 95
    assert lstm["test goal"] == "met" and lstm["other-day goal"] == "missed"  # 3.0 / 1.4 > 2
    assert lstm["october/test"] == 3.0e-3 / 1.40e-3
    assert b["test goal"] == "" and b["goal mse_rad2"] == "" and b["other-day goal"] == "met"
    assert set(seen) == {("test-both", "both"), ("crossday", "left")}
    scores[("cnn.pt", "test-both")] = {"mse": 2.5e-3, "within_5deg": 94.0}   # the share misses
    assert goals.table_i_goals(entries[:1], Path("root"), config.PROFILES["smoke"])[0]["test goal"] == "missed"

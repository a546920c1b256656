"""Notebook 01's expert comparison: label rows of recorded sets beside the real runs."""
from __future__ import annotations

import numpy as np
import pytest

from helpers import make_log
from lib import config
from lib.study import experts
from lib.study.realstats import label_stats

REAL = {"pd": {"folder": "f", "n": 9, "mean_abs_rate": 0.5, "ac_0.2s": 0.8, "std": 0.1,
               "big_share": 0.2}}


def test_label_rows_pool_the_left_lens_and_check_the_goal():
    logs = [make_log(40, cameras=("left", "right"), run="a"), make_log(30, run="b")]
    rows = experts.label_rows({"pd_train": logs, "human_ccw": logs}, REAL)
    assert [(r["expert"], r["data"]) for r in rows] == [
        ("pd", "real (f)"), ("pd", "simulated pd_train"), ("person", "simulated human_ccw")]
    sim = rows[1]
    per = [label_stats(lg.stamps_ns[lg.camera == "left"] / 1e9, lg.steering[lg.camera == "left"])
           for lg in logs]
    assert sim["n"] == 70 == sum(p["n"] for p in per)               # left lens only
    want = np.average([p["mean_abs_rate"] for p in per], weights=[p["n"] for p in per])
    assert sim["rate_rad_s"] == pytest.approx(want)
    ok = experts.goal_check({"mean_abs_rate": sim["rate_rad_s"], "ac_0.2s": sim["ac_0.2s"]},
                            REAL["pd"])["ok"]
    assert sim["goal"] == ("met" if ok else "missed")
    assert rows[2]["goal"] == ""                                     # no real person run given


@pytest.mark.skipif(config.real_data_root() is None,
                    reason="RACECAR_REAL_DATA is unset: the real training runs are needed")
def test_real_label_stats_match_the_real_runs_traces():
    traces = experts.real_label_traces()
    stats = experts.real_label_stats()
    assert set(traces) == set(stats) == {"pd", "person"}
    for kind, (t, u) in traces.items():
        assert stats[kind]["n"] == len(t) and np.all(np.diff(t) > 0)
        assert stats[kind]["mean_abs_rate"] == pytest.approx(label_stats(t, u)["mean_abs_rate"])

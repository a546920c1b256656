"""The layout probes: the layouts are valid and the same in every call, a set spread over layouts
keeps its frame count (each part on its own layout and seeds), the table formats every probe, and
bad input gets one line."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lib import config
from lib.data.sources import load_logs
from lib.errors import ConfigError
from lib.sim.track import MIN_RADIUS, load_track
from lib.study import track_variety as tv

TINY = dataclasses.replace(config.PROFILES["smoke"], pd_train_frames=12, pd_test_frames=8, human_frames=8)


@pytest.fixture()
def workdir(tmp_path, monkeypatch):
    monkeypatch.setenv(config.WORKDIR_ENV, str(tmp_path))
    return tmp_path


def test_layouts_are_valid_tracks_written_once(workdir):
    paths = tv.layouts(2, ("paper",))
    assert len(paths) == 3 and paths[-1].name == "paper.json"
    tracks = [load_track(str(p)) for p in paths]
    assert all(t.min_radius >= MIN_RADIUS for t in tracks)
    assert len({round(t.length, 3) for t in tracks}) == 3          # three different layouts
    stamp = paths[0].stat().st_mtime_ns
    assert tv.layouts(2, ("paper",)) == paths                       # the same layouts again
    assert paths[0].stat().st_mtime_ns == stamp                     # not rewritten


def test_a_set_spread_over_layouts_keeps_its_frames(workdir):
    tracks = tv.layouts(2)
    sets = tv.variety_sets(TINY, tracks, workdir / "variety")
    assert list(sets) == ["pd_train", "pd_test", "human_ccw", "human_cw"]
    for name, want in (("pd_train", 12), ("pd_test", 8), ("human_ccw", 8)):
        logs = load_logs(sets[name], camera="left")
        assert sum(len(lg.steering) for lg in logs) == want            # 2 parts of half the frames
        assert {p.parts[-3] for p in sets[name]} == {"0", "1"}          # one part per layout
    a, b = (load_logs([p], camera="left")[0] for p in sets["pd_train"][:2])
    assert not np.array_equal(a.images[:3], b.images[:3])               # different layouts seen
    again = tv.variety_sets(TINY, tracks, workdir / "variety")
    assert again == sets                                                # reused, not recorded again


def test_probe_table_formats_every_probe():
    row = {"probe": "layouts-4random", "seed": 1, "test_mse_rad2": 1.234e-2, "test_left_mse_rad2": 1e-2,
           "test_right_mse_rad2": 1.5e-2, "october_mse_rad2": 5e-3, "pd_rate_rad_s": 0.3, "pd_ac_0.2s": 0.92,
           "person_rate_rad_s": 0.17, "person_ac_0.2s": 0.9}
    base = {**row, "probe": "as calibrated", "seed": 0}
    real = {"pd": {"mean_abs_rate": 0.72, "ac_0.2s": 0.8}, "person": {"mean_abs_rate": 0.18, "ac_0.2s": 0.88}}
    out = tv.probe_table([row, base], real)
    assert [r["training sets"] for r in out] == ["real runs (labels only)", "paper track (as calibrated)",
                                                 "4 random layouts"]
    assert tv.probe_name({"probe": "layouts-4random+paper+real_feb"}) == "4 random + paper track + reconstructed track"
    assert tv.probe_name({"probe": "track real_feb_trim-0.042", "offset_rad": -0.042}) == "reconstructed track, trim -0.042 rad"
    assert out[2]["test MSE"] == "1.23e-02" and out[2]["PD rate rad/s / ac 0.2 s"] == "0.30 / 0.92"
    assert out[2]["sim pd_test, paper track"] == ""                 # not scored across layouts
    row["sim_pd_test_paper_mse_rad2"] = 8.8e-3
    assert tv.probe_table([row])[0]["sim pd_test, paper track"] == "8.80e-03"
    assert out[0]["PD rate rad/s / ac 0.2 s"] == "0.72 / 0.80"
    assert len(tv.probe_table([row])) == 1


@pytest.mark.parametrize("n_random, named", [(-1, ()), (65, ()), (0, ()), (2, ("oval",))])
def test_bad_layouts_get_one_line(n_random, named, workdir):
    with pytest.raises(ConfigError, match="need at least one layout"):
        tv.layouts(n_random, named)


def test_cli_refuses_bad_layouts(workdir, capsys):
    assert tv._cli(["--random", "65"]) == 2
    err = capsys.readouterr().err.strip()
    assert "random layouts" in err and "\n" not in err

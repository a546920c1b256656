"""lib.study.october: the paper's CNN protocol (one recording split by time) and the CLI's --span."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from lib import config
from lib.errors import ConfigError, DataError
from lib.study import october
from tests.helpers import make_log, make_real_folder


def test_time_span_splits_by_time_without_overlap():
    log = make_log(n=30, h=8, w=8)
    first, last = october.time_span(log, 0.0, 2 / 3), october.time_span(log, 2 / 3, 1.0)
    assert len(first) + len(last) == len(log)
    assert first.stamps_ns.max() < last.stamps_ns.min()
    assert len(first) == 20 and last.stamps_ns.max() == log.stamps_ns.max()


def test_time_span_of_a_log_with_a_gap_follows_time_not_frame_count():
    log = make_log(n=20, h=8, w=8, gaps=(4,))          # frames 0-4 at 0-4 periods, 5-19 at 10-24
    half = october.time_span(log, 0.0, 0.5)             # t < 12 periods: frames 0-6, not 0-9
    t = log.stamps_ns
    assert np.all(half.stamps_ns < t.min() + 0.5 * (t.max() - t.min()))
    assert len(half) == 7


@pytest.mark.parametrize("text,match", [("0.5", "START:END"), ("a:b", "START:END"),
                                        ("0.7:0.2", "START < END"), ("0:1.5", "END <= 1"), ("1/0:1", "START:END")])
def test_parse_span_rejects_bad_text(text, match):
    assert october.parse_span("2/3:1") == (2 / 3, 1.0) and october.parse_span("0:0.5") == (0.0, 0.5)
    with pytest.raises(ConfigError, match=match):
        october.parse_span(text)


def test_time_span_with_nothing_left_is_an_error():
    log = make_log(n=2, h=8, w=8)
    with pytest.raises(DataError, match="no frame in the time span"):
        october.time_span(log, 0.2, 0.8)


def test_cli_span_trains_and_scores_on_separate_parts(tmp_path):
    folder = make_real_folder(tmp_path, n=12, cameras=("left",), name="cnn_like")
    out = tmp_path / "m.pt"
    run = lambda *a: subprocess.run([sys.executable, "-m", "lib", *a], capture_output=True, text=True)  # noqa: E731
    r = run("train", "--model", "cnn", "--data", str(folder), "--camera", "left", "--span", "0:2/3",
            "--out", str(out), "--profile", "smoke", "--epochs", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    r = run("evaluate", "--model", str(out), "--data", str(folder), "--camera", "left", "--span", "2/3:1", "--json")
    assert r.returncode == 0, r.stderr
    import json
    assert json.loads(r.stdout)["n"] == 4          # frames 8..11 of 12 (the last third of the time span)
    r = run("evaluate", "--model", str(out), "--data", str(folder), "--span", "0.9:0.1")
    assert r.returncode == 2 and "START < END" in r.stderr and "Traceback" not in r.stderr


def test_october_split_on_the_real_folder(real_root):
    train, test = october.october_split(real_root, config.PROFILES["default"])
    assert train.stamps_ns.max() < test.stamps_ns.min()
    whole = october.load_logs([october.october_folder(real_root)], "left")[0]
    assert len(train) + len(test) == len(whole) and set(train.camera) == {"left"}
    assert 1.5 < len(train) / len(test) < 2.5      # two thirds of the time, not of the frames

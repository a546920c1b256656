"""``python -m lib drive``: one-line errors for bad tracks and arguments, the JSON summary."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from lib import config
from lib.cli import main

BAD_TRACKS = {
    "not_json.json": "{centerline: [",
    "list.json": "[[0, 0], [1, 0], [1, 1]]",
    "no_centerline.json": '{"name": "x"}',
    "too_few.json": '{"centerline": [[0, 0], [1, 0], [1, 1]]}',
    "crossing.json": '{"centerline": [[0, 0], [4, 4], [4, 0], [0, 4]]}',
    "tight.json": '{"centerline": [[0, 0], [1, 0], [1, 1], [0, 1]]}',
    "binary.json": b"\xff\xfe\x00garbage",
}


@pytest.mark.parametrize("name", sorted(BAD_TRACKS))
def test_bad_track_files_give_one_line_errors(tmp_path, capsys, name):
    path = tmp_path / name
    content = BAD_TRACKS[name]
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    code = main(["drive", "--track", str(path), "--controller", "manual"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and str(path) in err and "Traceback" not in err


def test_missing_track_file_in_a_subprocess(tmp_path):
    missing = tmp_path / "nope.json"
    p = subprocess.run([sys.executable, "-m", "lib", "drive", "--track", str(missing)],
                       cwd=config.ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    assert str(missing) in p.stderr


@pytest.mark.parametrize("args", [["--speed", "0"], ["--speed", "-1"], ["--speed", "nan"],
                                  ["--laps", "0"], ["--laps", "1.5"], ["--start", "1"],
                                  ["--start", "-0.1"], ["--latency-ms", "-5"],
                                  ["--direction", "up"]])
def test_bad_numbers_are_rejected(capsys, args):
    with pytest.raises(SystemExit) as exc:
        main(["drive", *args])
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


def test_drive_json(capsys):
    code = main(["drive", "--track", "oval", "--controller", "manual", "--speed", "1.2",
                 "--laps", "1", "--start", "0.25", "--direction", "cw", "--seed", "0",
                 "--latency-ms", "40", "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == 0 and len(out) == 1
    s = json.loads(out[0])
    for key in ("laps_completed", "off_track", "mean_abs_cte_m", "max_abs_cte_m",
                "mean_abs_dsteer", "sim_time_s", "wall_time_s", "frames"):
        assert key in s
    assert s["laps_completed"] == 1 and s["off_track"] == 0
    assert s["frames"] == pytest.approx(s["sim_time_s"] / config.DT + 1)


def test_drive_text_summary(capsys):
    code = main(["drive", "--track", "oval", "--controller", "manual", "--max-time", "2"])
    out = capsys.readouterr().out
    assert code == 0 and "ended by max_time" in out and "|CTE| mean" in out

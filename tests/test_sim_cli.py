"""``python -m lib drive``: one-line errors for bad tracks and arguments, the JSON summary."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from lib import config
from lib.cli import build_parser, main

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


# ---- hardening (issue 15) ---------------------------------------------------------------------
@pytest.mark.parametrize("args", [["--laps", "1000000000"], ["--laps", "9" * 400],
                                  ["--speed", "1e6"], ["--speed", "3.01"], ["--heading", "1e300"],
                                  ["--heading", "3.2"], ["--latency-ms", "1e300"],
                                  ["--actuation-ms", "1001"], ["--max-time", "1e9"],
                                  ["--max-time", "3601"], ["--seed", "-1"]])
def test_out_of_range_arguments_are_one_line_errors(capsys, args):
    with pytest.raises(SystemExit) as exc:
        main(["drive", *args])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1
    assert "at most" in err or "in [" in err
    assert len(err) < 300                                  # a 400-digit argument is not echoed


@pytest.mark.parametrize("args,pattern", [
    (["--laps", "5000"], "over the 3600 s maximum"),          # 5000 laps x 21 m at 0.6 m/s
    (["--laps", "2000", "--speed", "3"], "over the 3600 s maximum"),
    (["--lateral", "5"], "inside the lane")])
def test_runs_beyond_the_limits_are_refused_at_once(capsys, args, pattern):
    import time

    t0 = time.perf_counter()
    code = main(["drive", "--track", "oval", *args])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and pattern in err
    assert time.perf_counter() - t0 < 5.0


def test_huge_tracks_are_refused_at_once(tmp_path, capsys):
    import time

    path = tmp_path / "c100.json"
    path.write_text(json.dumps({"centerline": [[100 * np.cos(a), 100 * np.sin(a)]
                                               for a in np.linspace(0, 6.28, 100, endpoint=False)]}))
    t0 = time.perf_counter()
    code = main(["drive", "--track", str(path)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and str(path) in err and "budget" in err
    assert time.perf_counter() - t0 < 5.0


def test_drive_restores_the_sigterm_handler(capsys):
    import signal

    before = signal.getsignal(signal.SIGTERM)
    from lib.cli import drive as drive_cmd

    args = build_parser().parse_args(["drive", "--track", "oval", "--max-time", "0.1"])
    assert drive_cmd.drive(args) == 0
    assert signal.getsignal(signal.SIGTERM) is before


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_a_signal_during_drive_record_leaves_no_bag_or_partial(tmp_path, sig):
    """SIGTERM is handled like Ctrl-C: the recorder aborts the writer, nothing stays behind."""
    import signal
    import time

    bag = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "lib", "drive", "--record", str(bag), "--laps", "50",
                          "--max-time", "600"], cwd=config.ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 60
        while not list(tmp_path.iterdir()) and time.time() < deadline:   # recording started
            time.sleep(0.2)
        assert list(tmp_path.iterdir()), "the recording never started"
        time.sleep(0.5)
        p.send_signal(getattr(signal, sig))
        _, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 128 + getattr(signal, sig)
    assert len(err.strip().splitlines()) == 1 and "interrupted" in err
    assert list(tmp_path.iterdir()) == []

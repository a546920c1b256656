"""``python -m lib info`` and ``python -m lib import-real``: output, and bad input as exit 2."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from helpers import BAD_CASES, bad_bag, bag_path, make_real_folder, write_log
from lib import config
from lib.cli import main


def run(capsys, *argv):
    """(exit code, stdout, stderr) of ``python -m lib argv`` run in this process."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_info_text_and_json(tmp_path, capsys):
    path = bag_path(tmp_path, "mcap")
    write_log(path, "mcap", n=5, cameras=("left", "right"))
    code, out, err = run(capsys, "info", path)
    assert code == 0 and err == ""
    for text in ("format    mcap", config.TOPIC_LEFT, "nav_msgs/msg/Odometry", "paired    10",
                 "unpaired  0", "duration  0.165 s"):
        assert text in out
    code, out, _ = run(capsys, "info", path, "--json", "--image-topic", config.TOPIC_RIGHT)
    info = json.loads(out)
    assert code == 0 and info["format"] == "mcap" and info["paired"] == 5
    assert info["image_topics"] == [config.TOPIC_RIGHT] and info["image_shape"] == [24, 32, 3]
    assert {t["name"]: t["count"] for t in info["topics"]}[config.TOPIC_ODOM] == 5


def test_info_counts_unpaired(tmp_path, capsys):
    path = bag_path(tmp_path, "ros1")
    write_log(path, "ros1", n=4, lag_ns=60_000_000)  # each command 60 ms before its frame
    code, out, _ = run(capsys, "info", path, "--json", "--max-skew", "0.05")
    info = json.loads(out)
    # each frame's newest command is 20 ms old, but the last frame's is 60 ms old
    assert code == 0 and (info["paired"], info["unpaired"]) == (3, 1)


def test_import_real_and_info_of_a_real_folder(tmp_path, capsys):
    folder = make_real_folder(tmp_path, n=3, cameras=("left",), quirk=True)
    code, out, _ = run(capsys, "info", folder)
    assert code == 0 and "format    real" in out and "renamed   3" in out
    out_bag = tmp_path / "real.bag"
    code, out, err = run(capsys, "import-real", folder, out_bag)  # .bag: ros1
    assert code == 0 and out_bag.is_file() and "3 frames" in out and err == ""
    code, out, _ = run(capsys, "info", out_bag, "--json")
    info = json.loads(out)
    assert info["format"] == "ros1" and info["paired"] == 3
    assert info["image_topics"] == [config.TOPIC_LEFT + "/compressed"]
    code, _, err = run(capsys, "import-real", folder, out_bag)
    assert code == 2 and "exists already" in err


@pytest.mark.parametrize("case", BAD_CASES)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, case):
    path, kwargs, pattern = bad_bag(tmp_path, case)
    argv = ["info", path]
    if "image_topic" in kwargs:
        argv += ["--image-topic", kwargs["image_topic"]]
    elif case.startswith("ambiguous"):
        argv += ["--image-topic", config.TOPIC_LEFT, "--image-topic", config.TOPIC_RIGHT,
                 "--steering-topic", "/nope"]
        pattern = "no topic '/nope'"
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(path) in lines[0]
    assert "Traceback" not in err


def test_bad_real_folder_exits_2(tmp_path, capsys):
    folder = make_real_folder(tmp_path, n=2)
    next(folder.glob("*_left.jpg")).unlink()
    code, _, err = run(capsys, "info", folder)
    assert code == 2 and len(err.splitlines()) == 1 and "which is not in the folder" in err
    code, _, err = run(capsys, "import-real", folder, tmp_path / "x")
    assert code == 2 and len(err.splitlines()) == 1 and not (tmp_path / "x").exists()


def test_subprocess_entry_point(tmp_path):
    path, _, _ = bad_bag(tmp_path, "random:ros1")
    proc = subprocess.run([sys.executable, "-m", "lib", "info", str(path)], cwd=config.ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert len(proc.stderr.splitlines()) == 1 and str(path) in proc.stderr

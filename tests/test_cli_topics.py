"""train and evaluate read bags with other topic names through --image-topic / --steering-topic."""
from __future__ import annotations

import json

import pytest

from helpers import PERIOD, T0, bag_path, frames
from lib.cli import main
from lib.data import DriveLogWriter
from lib.data.log import IMAGE_TYPE

TOPIC, STEER = "/camera/image_raw", "/my/steering"


@pytest.fixture
def two_steering_topics(tmp_path):
    """A bag with one image topic of its own name and two steering topics (ambiguous)."""
    path = bag_path(tmp_path, "sqlite3")
    with DriveLogWriter(path, "sqlite3") as w:
        for i, img in enumerate(frames(40, 360, 640, seed=1)):
            stamp = T0 + i * PERIOD
            w.write_message(STEER, "ackermann_msgs/msg/AckermannDriveStamped", stamp,
                            w.steering_msg(stamp, 0.005 * (i % 7), 0.6))
            w.write_message(TOPIC, IMAGE_TYPE, stamp, w.image_msg(stamp, img))
            w.write_steering(stamp, 0.3, 0.6)          # the ZED steering topic too
    return path


def test_train_and_evaluate_take_the_topics(tmp_path, two_steering_topics, capsys):
    out = tmp_path / "m.pt"
    base = ["--data", str(two_steering_topics), "--image-topic", TOPIC, "--steering-topic", STEER]
    assert main(["train", "--model", "cnn", "--out", str(out), "--profile", "smoke",
                 "--epochs", "1", "--quiet", *base]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--model", str(out), "--json", *base]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["n"] == 40 and result["mse"] >= 0


def test_without_the_topics_the_ambiguity_is_one_line(tmp_path, two_steering_topics, capsys):
    code = main(["train", "--model", "cnn", "--out", str(tmp_path / "m.pt"), "--profile",
                 "smoke", "--epochs", "1", "--quiet", "--data", str(two_steering_topics)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "2 steering topics" in err[0]
    assert not (tmp_path / "m.pt").exists()

"""Bags: round trips through the three formats, the pairing rule, bad input."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from helpers import (BAD_CASES, PERIOD, T0, bad_bag, bag_path, frames, storage_file,
                     write_log)
from lib import config
from lib.data import DriveLogWriter, bag_info, pair_latest, read_drive_log
from lib.data.log import ACKERMANN_MD5, COMPRESSED_TYPE, FORMATS, STEERING_TYPE, typestore
from lib.data.rosbag_read import _Reader
from lib.errors import BagError

AUTHORS_TOPIC = "/zed/zed_node/rgb_raw/image_raw_color"
BOTH = [config.TOPIC_LEFT, config.TOPIC_RIGHT]


def test_ackermann_registered_with_the_ros1_md5():
    assert ACKERMANN_MD5 == "1fd5d7f58889cefd44d29f6653240d0c"
    assert typestore(True).generate_msgdef(STEERING_TYPE)[1] == ACKERMANN_MD5
    assert STEERING_TYPE in typestore(False).types


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_raw_both_lenses(tmp_path, fmt):
    path = bag_path(tmp_path, fmt)
    truth = write_log(path, fmt, n=6, cameras=("left", "right"))
    log = read_drive_log(path, image_topic=BOTH)
    assert list(log.camera) == ["left"] * 6 + ["right"] * 6
    assert np.array_equal(log.images, np.concatenate([truth["images"]["left"],
                                                      truth["images"]["right"]]))
    assert np.array_equal(log.stamps_ns, np.tile(truth["stamps"], 2))
    assert log.stamps_ns.dtype == np.int64 and log.steering.dtype == np.float32
    assert np.array_equal(log.steering, np.tile(truth["angles"], 2))
    assert log.n_unpaired == 0 and log.steering_topic == config.TOPIC_STEER
    assert log.image_topics == tuple(BOTH) and log.source == path
    assert log.run == "log" and log.images.flags.writeable
    assert np.allclose(log.speed, config.SPEED_LOW)
    log.images[0, 0, 0] = 1  # a fresh array: drawing on it is allowed


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("encoding", ["bgr8", "rgb8", "mono8", "bgra8", "rgba8"])
def test_round_trip_raw_encodings(tmp_path, fmt, encoding):
    path = bag_path(tmp_path, fmt)
    imgs = frames(3, 10, 14, seed=3)
    with DriveLogWriter(path, fmt) as w:
        for i, img in enumerate(imgs):
            w.write_steering(T0 + i * PERIOD, 0.1 * i, 0.6)
            w.write_image("left", T0 + i * PERIOD, img, encoding=encoding)
    log = read_drive_log(path)
    want = imgs
    if encoding == "mono8":
        want = np.stack([cv2.cvtColor(cv2.cvtColor(x, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
                         for x in imgs])
    assert log.images.shape == (3, 10, 14, 3) and np.array_equal(log.images, want)


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_jpeg_and_png(tmp_path, fmt):
    path = bag_path(tmp_path, fmt, "jpeg")
    truth = write_log(path, fmt, n=5, cameras=("left", "right"), compressed=True, h=48, w=64,
                      smooth=True)
    info = bag_info(path)
    assert {t["name"] for t in info["topics"] if t["type"] == COMPRESSED_TYPE} == {
        config.TOPIC_LEFT + "/compressed", config.TOPIC_RIGHT + "/compressed"}
    log = read_drive_log(path, image_topic=BOTH)  # raw names find their /compressed twins
    assert log.image_topics == (config.TOPIC_LEFT + "/compressed",
                                config.TOPIC_RIGHT + "/compressed")
    want = np.concatenate([truth["images"]["left"], truth["images"]["right"]]).astype(int)
    assert np.abs(log.images.astype(int) - want).mean() < 3.0  # JPEG is lossy, but close

    png = bag_path(tmp_path, fmt, "png")
    imgs = frames(3, 12, 16, seed=5)
    with DriveLogWriter(png, fmt) as w:
        for i, img in enumerate(imgs):
            w.write_steering(T0 + i * PERIOD, 0.0, 0.6)
            w.write_compressed("right", T0 + i * PERIOD, cv2.imencode(".png", img)[1].tobytes(),
                               "png")
    log = read_drive_log(png)
    assert np.array_equal(log.images, imgs) and set(log.camera) == {"right"}


def brute_force_pairing(img, steer, skew):
    """The pairing rule written out plainly: latest command at or before, within the skew."""
    out = []
    for t in img:
        best = -1
        for k, s in enumerate(steer):
            if s <= t and t - s <= skew and (best < 0 or s >= steer[best]):
                best = k
        out.append(best)
    return np.array(out)


def test_pair_latest_matches_the_rule_with_ties():
    rng = np.random.default_rng(0)
    steer = np.sort(rng.integers(0, 2000, 300))
    steer[10:13] = steer[10]  # equal stamps: the last recorded wins
    img = rng.integers(-100, 2100, 400)
    img[0] = steer[10]
    got = pair_latest(img, steer, 25)
    assert np.array_equal(got, brute_force_pairing(img, steer, 25))
    assert got[0] == 12 and (got < 0).any() and (got >= 0).any()
    shuffled = steer[rng.permutation(len(steer))]  # commands need not arrive in stamp order
    assert np.array_equal(pair_latest(img, shuffled, 25), brute_force_pairing(img, shuffled, 25))


@pytest.mark.parametrize("fmt", ["sqlite3", "ros1"])
def test_pairing_on_jittered_stamps_with_dropped_commands(tmp_path, fmt):
    rng = np.random.default_rng(1)
    n = 60
    img_t = T0 + PERIOD * np.arange(n) + rng.integers(-8_000_000, 8_000_000, n)
    cmd_t = T0 + PERIOD * np.arange(n) - 15_000_000 + rng.integers(-10_000_000, 10_000_000, n)
    keep = np.ones(n, bool)
    keep[[5, 6, 7, 8, 20, 40, 41, 42, 43, 44]] = False  # dropped commands: some images unpaired
    cmd_t, angles = cmd_t[keep], np.linspace(-0.4, 0.4, n)[keep].astype(np.float32)
    imgs = frames(n, 8, 8, seed=2)
    path = bag_path(tmp_path, fmt)
    with DriveLogWriter(path, fmt) as w:
        events = [(int(t), 0, k) for k, t in enumerate(cmd_t)] + [(int(t), 1, i) for i, t in
                                                                  enumerate(img_t)]
        for t, kind, k in sorted(events):
            if kind == 0:
                w.write_steering(t, float(angles[k]), 0.6)
            else:
                w.write_image("left", t, imgs[k])
    skew = 0.1
    want = brute_force_pairing(img_t, cmd_t, int(skew * 1e9))
    log = read_drive_log(path, max_skew_s=skew)
    assert log.n_unpaired == int(np.sum(want < 0)) > 0
    assert np.array_equal(log.stamps_ns, img_t[want >= 0])
    assert np.array_equal(log.steering, angles[want[want >= 0]])
    assert np.array_equal(log.images, imgs[want >= 0])
    assert read_drive_log(path, max_skew_s=0.01).n_unpaired > log.n_unpaired


def test_command_exactly_at_the_image_stamp_counts_one_after_does_not(tmp_path):
    path = bag_path(tmp_path, "sqlite3")
    img = frames(2, 4, 4)
    with DriveLogWriter(path, "sqlite3") as w:
        w.write_steering(T0, 0.1, 0.6)
        w.write_image("left", T0, img[0])
        w.write_image("left", T0 + PERIOD, img[1])
        w.write_steering(T0 + PERIOD + 1, 0.2, 0.6)
    log = read_drive_log(path)
    assert list(log.steering) == [pytest.approx(0.1)] * 2


def test_unknown_camera_topic_and_autodetection(tmp_path):
    path = bag_path(tmp_path, "mcap")
    with DriveLogWriter(path, "mcap") as w:
        for i, img in enumerate(frames(3, 6, 6)):
            w.write_steering(T0 + i * PERIOD, 0.0, 0.6)
            w.write_image("left", T0 + i * PERIOD, img, topic=AUTHORS_TOPIC)
    log = read_drive_log(path)
    assert set(log.camera) == {AUTHORS_TOPIC} and len(log) == 3


def test_writer_is_atomic_and_refuses_to_overwrite(tmp_path):
    path = bag_path(tmp_path, "sqlite3")
    with pytest.raises(RuntimeError):
        with DriveLogWriter(path, "sqlite3") as w:
            w.write_steering(T0, 0.0, 0.6)
            assert not path.exists()  # only the temporary name exists while writing
            raise RuntimeError("simulated crash")
    assert list(tmp_path.iterdir()) == []  # removed on exception
    write_log(path, "sqlite3", n=2)
    with pytest.raises(BagError, match="exists already"):
        DriveLogWriter(path, "sqlite3")
    with pytest.raises(BagError, match=r"\.bag suffix"):
        DriveLogWriter(tmp_path / "x", "ros1")
    with DriveLogWriter(tmp_path / "y.bag", "ros1") as w:
        with pytest.raises(BagError, match="not finite"):
            w.write_steering(T0, float("nan"), 0.6)
        with pytest.raises(BagError, match="camera"):
            w.write_image("middle", T0, frames(1, 4, 4)[0])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log", "y.bag"]


def test_empty_connection_filter_is_never_passed(tmp_path):
    path = bag_path(tmp_path, "sqlite3")
    write_log(path, "sqlite3", n=2)
    reader = _Reader(path, "sqlite3")
    try:
        with pytest.raises(BagError, match="no connection"):
            list(reader.messages(["/not/there"]))
    finally:
        reader.close()


# --------------------------------------------------------------------------------------------
# Bad input: every case is a BagError naming the file
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", BAD_CASES)
def test_bad_input_is_a_bag_error_naming_the_file(tmp_path, case):
    path, kwargs, pattern = bad_bag(tmp_path, case)
    with pytest.raises(BagError, match=pattern) as err:
        read_drive_log(path, **kwargs)
    message = str(err.value)
    assert str(path) in message and "\n" not in message


def test_missing_path_and_storage_file(tmp_path):
    with pytest.raises(BagError, match="no such file"):
        read_drive_log(tmp_path / "nothing.bag")
    path = bag_path(tmp_path, "sqlite3")
    write_log(path, "sqlite3", n=2)
    with pytest.raises(BagError, match="pass the bag folder"):
        read_drive_log(storage_file(path))
    with pytest.raises(BagError, match="max_skew_s"):
        read_drive_log(path, max_skew_s=-1.0)

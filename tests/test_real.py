"""The authors' real folders: reader, quirks, converter (fixture folders, and the real data)."""
from __future__ import annotations

import csv
from datetime import datetime, timezone

import cv2
import numpy as np
import pytest

from helpers import bag_path, frames, make_real_folder
from lib import config
from lib.data import import_real, open_log, read_drive_log, read_real_folder
from lib.data.real import REAL_YEAR, stamp_from_name
from lib.errors import BagError

REAL_COUNTS = {config.REAL_TRAIN_DIRS[0]: 1571, config.REAL_TRAIN_DIRS[1]: 1654,
               config.REAL_TEST_DIR: 829, config.REAL_CROSSDAY_DIR: 1130}


def test_stamps_from_file_names():
    ns, cam = stamp_from_name("02_15_14_37_06_430_left.jpg")
    sec = int(datetime(REAL_YEAR, 2, 15, 14, 37, 6, tzinfo=timezone.utc).timestamp())
    assert (ns, cam) == (sec * 10**9 + 430 * 10**6, "left")
    assert stamp_from_name("10_31_14_12_36_024_resized.jpg")[1] == "left"
    assert stamp_from_name("02_22_16_13_36_220_right.jpg")[1] == "right"
    with pytest.raises(ValueError):
        stamp_from_name("frame_0001.jpg")


def test_fixture_folder_both_cameras_and_dispatch(tmp_path):
    folder = make_real_folder(tmp_path, n=5)
    log = read_real_folder(folder)
    assert list(log.camera) == ["left"] * 5 + ["right"] * 5 and log.n_renamed == 0
    assert np.all(np.diff(log.stamps_ns[:5]) > 0) and log.images.shape == (10, 32, 32, 3)
    assert np.allclose(log.steering[:5], 0.1 * np.arange(5) - 0.2, atol=1e-6)
    assert log.run == folder.name and log.source == folder
    assert len(read_real_folder(folder, camera="right")) == 5
    assert len(read_real_folder(folder, max_frames=2)) == 4
    same = open_log(folder)  # open_log routes a real folder to read_real_folder
    assert np.array_equal(same.images, log.images) and np.array_equal(same.steering, log.steering)
    assert len(open_log(folder, image_topic="left")) == 5
    assert len(open_log(folder, image_topic=config.TOPIC_RIGHT)) == 5
    assert len(open_log(folder, camera="right", max_frames=2)) == 2
    with pytest.raises(BagError, match="a real CSV \\+ JPEG folder, not a bag"):
        read_drive_log(folder)  # the rosbag reader does not route


def test_resized_name_quirk_is_found_and_counted(tmp_path):
    folder = make_real_folder(tmp_path, n=4, cameras=("left",), quirk=True)
    log = read_real_folder(folder)
    assert log.n_renamed == 4 and set(log.camera) == {"left"} and len(log) == 4


@pytest.mark.parametrize("fmt", ["sqlite3", "mcap", "ros1"])
def test_import_real_keeps_jpeg_bytes_and_labels(tmp_path, fmt):
    folder = make_real_folder(tmp_path, n=4)
    out = import_real(folder, bag_path(tmp_path, fmt, "real"), fmt=fmt)
    back = read_drive_log(out, image_topic=[config.TOPIC_LEFT, config.TOPIC_RIGHT], max_skew_s=0)
    ref = read_real_folder(folder)
    assert np.array_equal(back.images, ref.images)  # the same JPEG bytes decode identically
    assert np.array_equal(back.steering, ref.steering) and np.array_equal(back.camera, ref.camera)
    assert np.array_equal(back.stamps_ns, ref.stamps_ns) and back.n_unpaired == 0
    with pytest.raises(BagError, match="exists already"):
        import_real(folder, out, fmt=fmt)


def test_import_real_separates_one_instant_with_two_labels(tmp_path):
    folder = make_real_folder(tmp_path, n=2)
    csv_path = next(folder.glob("*.csv"))
    rows = csv_path.read_text().splitlines()
    # give the right frame of instant 0 the left frame's stamp but its own label
    left, right = rows[0].split(",")[0], rows[1].split(",")[0]
    same = left.replace("_left", "_right")
    (folder / right).rename(folder / same)
    rows[1] = rows[1].replace(right, same)
    csv_path.write_text("\n".join(rows) + "\n")
    ref = read_real_folder(folder)
    back = read_drive_log(import_real(folder, tmp_path / "b", "sqlite3"),
                          image_topic=[config.TOPIC_LEFT, config.TOPIC_RIGHT], max_skew_s=0)
    assert np.array_equal(back.steering, ref.steering)
    assert np.abs(back.stamps_ns - ref.stamps_ns).max() == 1


def test_bad_real_folders(tmp_path):
    folder = make_real_folder(tmp_path, n=3, name="missing")
    csv_path = next(folder.glob("*.csv"))
    csv_path.write_text(csv_path.read_text() + "02_15_14_37_09_999_left.jpg,0.1,0.6\n")
    with pytest.raises(BagError, match=r"missing.csv:7: names 02_15_14_37_09_999_left.jpg"):
        read_real_folder(folder)

    folder = make_real_folder(tmp_path, n=3, name="mixed")
    victim = sorted(folder.glob("*_right.jpg"))[1]
    victim.write_bytes(cv2.imencode(".jpg", frames(1, 20, 30, smooth=True)[0])[1].tobytes())
    with pytest.raises(BagError, match=f"{victim.name}: image of mixed size"):
        read_real_folder(folder)

    folder = make_real_folder(tmp_path, n=2, name="nan")
    csv_path = next(folder.glob("*.csv"))
    csv_path.write_text(csv_path.read_text().replace("-0.200000", "nan", 1))
    with pytest.raises(BagError, match="nan.csv:1: .*not finite"):
        read_real_folder(folder)

    folder = make_real_folder(tmp_path, n=2, name="broken")
    sorted(folder.glob("*.jpg"))[0].write_bytes(b"not a jpeg")
    with pytest.raises(BagError, match=r"broken.csv:1: .*\.jpg: not JPEG data"):
        read_real_folder(folder)

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(BagError, match="no bag in this folder"):
        open_log(empty)
    with pytest.raises(BagError, match="no CSV"):
        read_real_folder(empty)
    with pytest.raises(BagError, match="camera 'middle'"):
        read_real_folder(folder, camera="middle")


# --------------------------------------------------------------------------------------------
# The authors' data (skipped unless RACECAR_REAL_DATA is set)
# --------------------------------------------------------------------------------------------
def _csv_names(folder):
    (path,) = folder.glob("*.csv")
    with open(path, newline="") as fh:
        return [row[0] for row in csv.reader(fh) if row]


def test_real_counts_cameras_and_quirk(real_root):
    for rel, count in REAL_COUNTS.items():
        folder = real_root / rel
        log = read_real_folder(folder)
        names = _csv_names(folder)
        assert len(log) == count == len(names)
        assert log.images.shape == (count, config.REAL_SIZE, config.REAL_SIZE, 3)
        n_right = sum(n.endswith("_right.jpg") for n in names)
        assert int(np.sum(log.camera == "right")) == n_right
        assert int(np.sum(log.camera == "left")) == count - n_right
        for cam in ("left", "right"):  # time order within each camera
            assert np.all(np.diff(log.stamps_ns[log.camera == cam]) > 0)
        if rel == config.REAL_CROSSDAY_DIR:
            assert n_right == 0 and log.n_renamed == count  # every CSV name lacks _resized
        else:
            assert abs(2 * n_right - count) <= 1 and log.n_renamed == 0
    log = read_real_folder(real_root / config.REAL_TRAIN_DIRS[0])
    assert log.steering.max() > config.STEER_LIMIT  # labels are kept raw here


def test_real_import_round_trip(real_root, tmp_path):
    folder = real_root / config.REAL_TEST_DIR
    out = import_real(folder, tmp_path / "test.bag", fmt="ros1", max_frames=60)
    back = read_drive_log(out, image_topic=[config.TOPIC_LEFT, config.TOPIC_RIGHT], max_skew_s=0)
    ref = read_real_folder(folder, max_frames=60)
    assert len(back) == 120 and np.array_equal(back.images, ref.images)
    assert np.array_equal(back.steering, ref.steering)
    assert np.abs(back.stamps_ns - ref.stamps_ns).max() <= 2

"""Hardening of the data inputs (issue 15): each bad input is one line naming the file, exit 2."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import cv2
import numpy as np
import pytest

from helpers import PERIOD, T0, bag_path, frames, make_log, make_real_folder, write_log
from lib import config
from lib.cli import main
from lib.data import (DriveLogWriter, images, import_real, load_logs, log_info, open_log,
                      read_real_folder, rosbag_read)
from lib.data.dataset import build_frameset
from lib.data.log import IMAGE_TYPE
from lib.data.rosbag_write import sweep_partials
from lib.errors import BagError, DataError


def run(capsys, *argv):
    """(exit code, stdout, stderr) of ``python -m lib argv`` run in this process."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_error_line(err: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


def partials(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".partial"))


# --------------------------------------------------------------------------------------------
# 1. import-real checks every JPEG before the bag reaches its final name
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("damage", ["truncated", "random", "wrong_size", "png_as_jpeg"])
def test_import_real_refuses_a_bad_jpeg_and_leaves_no_bag(tmp_path, capsys, damage):
    folder = make_real_folder(tmp_path, n=4)
    victim = sorted(folder.glob("*_right.jpg"))[2]  # CSV line 6 (rows alternate left, right)
    data = victim.read_bytes()
    victim.write_bytes({
        "truncated": data[: len(data) // 2],
        "random": np.random.default_rng(0).bytes(len(data)),
        "wrong_size": cv2.imencode(".jpg", frames(1, 20, 30, smooth=True)[0])[1].tobytes(),
        "png_as_jpeg": cv2.imencode(".png", frames(1, 32, 32)[0])[1].tobytes(),
    }[damage])
    out = tmp_path / "out"
    for _ in range(2):  # a re-run gives the same error, not "exists already"
        code, stdout, err = run(capsys, "import-real", folder, out)
        line = one_error_line(err)
        assert code == 2 and stdout == "" and "exists already" not in line
        assert f"{folder.name}.csv:6: " in line and victim.name in line
        assert not out.exists() and partials(tmp_path) == []


# --------------------------------------------------------------------------------------------
# 7. an inflated message_count allocates nothing huge
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("compressed", [False, True])
def test_inflated_message_count_is_refused_without_a_huge_allocation(tmp_path, compressed):
    path = bag_path(tmp_path, "sqlite3")
    write_log(path, "sqlite3", n=3, compressed=compressed, h=48, w=64, smooth=True)
    meta = path / "metadata.yaml"
    text = meta.read_text()
    topic = config.TOPIC_LEFT + ("/compressed" if compressed else "")
    key = f"  - message_count: 3\n    topic_metadata:\n      name: {topic}\n"
    assert key in text
    meta.write_text(text.replace(key, key.replace("message_count: 3",
                                                   f"message_count: {2**53}")))
    with pytest.raises(BagError, match=f"counts {2**53} messages but 3 could be read"):
        open_log(path)


def test_raw_buffer_grows_beyond_what_the_storage_size_suggests(tmp_path, monkeypatch):
    path = bag_path(tmp_path, "mcap")
    truth = write_log(path, "mcap", n=40, h=8, w=8)
    real_init = rosbag_read._Reader.__init__

    def tiny_storage(self, *args):  # as if the storage were compressed 100x
        real_init(self, *args)
        self.storage_bytes = 100
    monkeypatch.setattr(rosbag_read._Reader, "__init__", tiny_storage)
    log = open_log(path)
    assert np.array_equal(log.images, truth["images"]["left"])


# --------------------------------------------------------------------------------------------
# 8. only regular files are read, with a size cap
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["fifo", "dev_zero"])
def test_fifo_or_device_in_place_of_a_jpeg(tmp_path, capsys, kind):
    folder = make_real_folder(tmp_path, n=2)
    victim = sorted(folder.glob("*_left.jpg"))[1]  # CSV line 3
    victim.unlink()
    if kind == "fifo":
        os.mkfifo(victim)
    else:
        victim.symlink_to("/dev/zero")
    for argv in (["info", folder], ["import-real", folder, tmp_path / "out"]):
        code, _, err = run(capsys, *argv)
        line = one_error_line(err)
        assert code == 2 and victim.name in line and "not a regular image file" in line
        assert f"{folder.name}.csv:3: " in line
    assert not (tmp_path / "out").exists()


def test_fifo_bag_and_fifo_csv_are_refused(tmp_path, capsys):
    fifo_bag = tmp_path / "x.bag"
    os.mkfifo(fifo_bag)
    code, _, err = run(capsys, "info", fifo_bag)
    assert code == 2 and "a FIFO, not a regular file" in one_error_line(err)
    zero_bag = tmp_path / "zero.bag"
    zero_bag.symlink_to("/dev/zero")
    code, _, err = run(capsys, "info", zero_bag)
    assert code == 2 and "zero.bag: a device, not a regular file" in one_error_line(err)
    folder = tmp_path / "real"
    folder.mkdir()
    os.mkfifo(folder / "labels.csv")
    code, _, err = run(capsys, "info", folder)
    assert code == 2 and "a FIFO, not a regular CSV" in one_error_line(err)


def test_oversized_image_file_is_refused(tmp_path, monkeypatch):
    folder = make_real_folder(tmp_path, n=2)
    monkeypatch.setattr(images, "MAX_IMAGE_BYTES", 100)
    with pytest.raises(BagError, match=r"csv:1: .*bytes, more than the 100 bytes allowed"):
        read_real_folder(folder)


# --------------------------------------------------------------------------------------------
# 14. label range checked where the CSV is parsed
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("value,what", [("1e308", "steering 1e[+]308 rad is beyond"),
                                        ("-3.5", "steering -3.5 rad is beyond"),
                                        ("inf", "steering inf is not finite")])
def test_csv_label_out_of_range_names_file_and_line(tmp_path, value, what):
    folder = make_real_folder(tmp_path, n=3, name="big")
    csv_path = next(folder.glob("*.csv"))
    rows = csv_path.read_text().splitlines()
    cells = rows[3].split(",")
    rows[3] = ",".join([cells[0], value, cells[2]])
    csv_path.write_text("\n".join(rows) + "\n")
    with pytest.raises(BagError, match=f"big.csv:4: {what}"):
        read_real_folder(folder)


def test_csv_speed_out_of_range_and_frameset_names_the_log(tmp_path):
    folder = make_real_folder(tmp_path, n=2, name="fast")
    csv_path = next(folder.glob("*.csv"))
    csv_path.write_text(csv_path.read_text().replace("0.600000023842", "1e40", 1))
    with pytest.raises(BagError, match="fast.csv:1: speed 1e[+]40 m/s is beyond"):
        read_real_folder(folder)
    log = make_log(n=4, source="/logs/odd")
    log.steering[2] = np.inf
    with pytest.raises(DataError, match=r"/logs/odd: 1 steering label\(s\) not finite .*frame 2"):
        build_frameset(log, (8, 8))


# --------------------------------------------------------------------------------------------
# 15. partials carry the pid; SIGTERM cleans up; a SIGKILL's partial is swept next time
# --------------------------------------------------------------------------------------------
WRITER_SCRIPT = """
import sys, time
from lib.data import DriveLogWriter
w = DriveLogWriter(sys.argv[1], "sqlite3")
for i in range(50):
    w.write_steering(10**18 + i, 0.0, 0.6)
print("ready", flush=True)
time.sleep(60)
"""


def _writer_process(path):
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(WRITER_SCRIPT), str(path)],
                            cwd=config.ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "ready"
    return proc


def test_sigterm_removes_the_partial(tmp_path):
    proc = _writer_process(tmp_path / "bag")
    (name,) = partials(tmp_path)
    assert f"-{proc.pid}." in name  # the partial names its writer's pid
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0 and "KeyboardInterrupt" in err
    assert list(tmp_path.iterdir()) == []


def test_sigkill_partial_is_swept_by_the_next_writer(tmp_path):
    proc = _writer_process(tmp_path / "bag")
    proc.kill()
    proc.communicate(timeout=60)
    assert len(partials(tmp_path)) == 1  # a SIGKILL cannot be handled
    alive = tmp_path / ".other.nohost-1.abcdefgh.partial"  # another host's: not ours to sweep
    alive.mkdir()
    write_log(tmp_path / "next", "sqlite3", n=2)
    assert partials(tmp_path) == [alive.name] and (tmp_path / "next").is_dir()
    assert sweep_partials(tmp_path) == []


def test_writer_restores_the_previous_sigterm_handler(tmp_path):
    def mine(signum, frame):
        raise SystemExit(3)
    previous = signal.signal(signal.SIGTERM, mine)
    try:
        with DriveLogWriter(tmp_path / "a", "sqlite3") as w:
            assert signal.getsignal(signal.SIGTERM) is not mine
            w.write_steering(T0, 0.0, 0.6)
        assert signal.getsignal(signal.SIGTERM) is mine
        w = DriveLogWriter(tmp_path / "b", "sqlite3")
        with pytest.raises(SystemExit):  # our handler cleans up, then calls the previous one
            signal.raise_signal(signal.SIGTERM)
        assert not (tmp_path / "b").exists() and partials(tmp_path) == []
        assert signal.getsignal(signal.SIGTERM) is mine
        w.abort()
    finally:
        signal.signal(signal.SIGTERM, previous)


# --------------------------------------------------------------------------------------------
# 16. no progress-bar fragments on a non-terminal stderr
# --------------------------------------------------------------------------------------------
def test_progress_bars_are_silent_off_a_terminal(tmp_path, capsys):
    path = bag_path(tmp_path, "sqlite3")
    write_log(path, "sqlite3", n=20, compressed=True, h=16, w=16, smooth=True)
    assert len(open_log(path, progress=True, threads=2)) == 20
    assert capsys.readouterr().err == ""
    with DriveLogWriter(tmp_path / "bad", "sqlite3") as w:
        w.write_steering(T0, 0.0, 0.6)
        w.write_compressed("left", T0, b"\xff\xd8\xff broken", "jpeg")
    with pytest.raises(BagError, match="truncated JPEG"):
        open_log(tmp_path / "bad", progress=True)
    assert capsys.readouterr().err == ""


# --------------------------------------------------------------------------------------------
# 17. quietly accepted before, refused now
# --------------------------------------------------------------------------------------------
def test_raw_image_with_more_data_than_its_size(tmp_path):
    path = bag_path(tmp_path, "sqlite3")
    with DriveLogWriter(path, "sqlite3") as w:
        msg = w.image_msg(T0, frames(1, 4, 4)[0])
        msg.data = np.concatenate([msg.data, np.zeros(48, np.uint8)])
        w.write_message(config.TOPIC_LEFT, IMAGE_TYPE, T0, msg)
        w.write_steering(T0, 0.0, 0.6)
    with pytest.raises(BagError, match="holds 96 bytes, not height x step = 48"):
        open_log(path)


def test_nan_speed_in_a_bag(tmp_path):
    path = bag_path(tmp_path, "mcap")
    with DriveLogWriter(path, "mcap") as w:
        w.write_image("left", T0, frames(1, 4, 4)[0])
        w.write_message(config.TOPIC_STEER, "ackermann_msgs/msg/AckermannDriveStamped", T0,
                        w.steering_msg(T0, 0.0, float("nan")))
    with pytest.raises(BagError, match=f"{path}.*steering command 0 .*speed nan is not finite"):
        open_log(path)


def test_duplicate_csv_rows(tmp_path):
    folder = make_real_folder(tmp_path, n=3, name="dup")
    csv_path = next(folder.glob("*.csv"))
    rows = csv_path.read_text().splitlines()
    csv_path.write_text("\n".join(rows + [rows[2]]) + "\n")
    with pytest.raises(BagError, match="dup.csv:7: .*same instant as line 3"):
        read_real_folder(folder)


def test_png_bytes_labelled_jpeg_in_a_bag(tmp_path):
    path = bag_path(tmp_path, "ros1")
    png = cv2.imencode(".png", frames(1, 8, 8)[0])[1].tobytes()
    with DriveLogWriter(path, "ros1") as w:
        w.write_steering(T0, 0.0, 0.6)
        w.write_compressed("left", T0, png, "jpeg")
    with pytest.raises(BagError, match="PNG bytes labelled JPEG"):
        open_log(path)


def test_negative_max_frames(tmp_path, capsys):
    folder = make_real_folder(tmp_path, n=2)
    code, _, err = run(capsys, "import-real", folder, tmp_path / "out", "--max-frames", "-5")
    assert code == 2 and "max_frames=-5: expected an integer >= 0" in one_error_line(err)
    with pytest.raises(DataError, match="max_frames=-1"):
        open_log(folder, max_frames=-1)
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------------------------
# 18. any frame size; topics through open_log / load_logs
# --------------------------------------------------------------------------------------------
def test_a_640x480_bag_trains_and_topics_pass_through_load_logs(tmp_path):
    path = bag_path(tmp_path, "sqlite3")
    topic, steer = "/camera/image_raw", "/my/steering"
    imgs = frames(4, 480, 640, seed=3)
    with DriveLogWriter(path, "sqlite3") as w:
        for i, img in enumerate(imgs):
            w.write_message(steer, "ackermann_msgs/msg/AckermannDriveStamped", T0 + i * PERIOD,
                            w.steering_msg(T0 + i * PERIOD, 0.01 * i, 0.6))
            w.write_message(topic, IMAGE_TYPE, T0 + i * PERIOD,
                            w.image_msg(T0 + i * PERIOD, img))
            w.write_steering(T0 + i * PERIOD, 0.3, 0.6)  # a second steering topic
    with pytest.raises(BagError, match="2 steering topics"):
        load_logs([path])
    (log,) = load_logs([path], image_topic=topic, steering_topic=steer)
    assert log.image_topics == (topic,) and log.steering_topic == steer
    assert np.allclose(log.steering, 0.01 * np.arange(4))
    fs = build_frameset(log, config.PILOTNET_HW)
    want = cv2.resize(cv2.resize(imgs[1][300:480], (224, 224), interpolation=cv2.INTER_AREA),
                      config.PILOTNET_HW[::-1], interpolation=cv2.INTER_AREA)
    assert np.array_equal(fs.frames[1], want)
    info = log_info(path, image_topic=topic, steering_topic=steer)
    assert info["image_shape"] == [480, 640, 3] and info["paired"] == 4


def test_import_real_still_round_trips(tmp_path):
    folder = make_real_folder(tmp_path, n=3)
    out = import_real(folder, tmp_path / "ok", "sqlite3")
    back = open_log(out, max_skew_s=0)
    assert np.array_equal(back.images, read_real_folder(folder).images)


def test_an_interrupt_while_the_writer_opens_leaves_no_partial(tmp_path, monkeypatch):
    """A SIGTERM (a KeyboardInterrupt by then) can land while rosbags is still being imported or
    the bag opened: the partial folder must go too."""
    import rosbags.rosbag2

    def interrupted(self):
        raise KeyboardInterrupt("signal 15")

    monkeypatch.setattr(rosbags.rosbag2.Writer, "open", interrupted)
    with pytest.raises(KeyboardInterrupt):
        DriveLogWriter(tmp_path / "bag", "sqlite3")
    assert list(tmp_path.iterdir()) == []
    from lib.data import rosbag_write
    assert not rosbag_write._ACTIVE                      # nothing left registered either

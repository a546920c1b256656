"""Shared test helpers (the one module tests import helpers from; no test module imports another).

Small drive logs for the data tests, generated in tmp_path (no binary file is committed); bad
bags; a tiny torch model (TinyNet); synthetic camera frames with a tape stripe.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from lib import config
from lib.data import FORMATS, DriveLog, DriveLogWriter
from lib.data.log import COMPRESSED_TYPE, IMAGE_TYPE, STEERING_TYPE

T0 = 1_700_000_000 * 10**9
"""First stamp of the fixtures, ns."""
PERIOD = int(config.DT * 1e9)
"""Nominal frame period, ns."""


def frames(n: int, h: int = 24, w: int = 32, seed: int = 0, smooth: bool = False) -> np.ndarray:
    """(n, h, w, 3) uint8 BGR test frames: random noise, or smooth gradients (JPEG-friendly)."""
    rng = np.random.default_rng(seed)
    if not smooth:
        return rng.integers(0, 256, (n, h, w, 3), dtype=np.uint8)
    yy, xx = np.mgrid[0:h, 0:w]
    out = np.empty((n, h, w, 3), np.uint8)
    for i in range(n):
        a, b, c = rng.uniform(0.5, 3.0, 3)
        out[i, ..., 0] = 128 + 100 * np.sin(a * xx / w * np.pi)
        out[i, ..., 1] = 128 + 100 * np.cos(b * yy / h * np.pi)
        out[i, ..., 2] = (c * 40 + xx + yy) % 256
    return out


def bag_path(tmp_path: Path, fmt: str, name: str = "log") -> Path:
    """Where a bag of ``fmt`` goes (ROS1 needs the .bag suffix)."""
    return tmp_path / (f"{name}.bag" if fmt == "ros1" else name)


def storage_file(bag: Path) -> Path:
    """The file that holds the messages: the .bag itself, or the .db3 / .mcap inside the folder."""
    if bag.is_file():
        return bag
    return next(p for p in bag.iterdir() if p.suffix in (".db3", ".mcap"))


def write_log(path: Path, fmt: str, n: int = 8, cameras=("left",), compressed: bool = False,
              h: int = 24, w: int = 32, lag_ns: int = 5_000_000, seed: int = 0,
              smooth: bool = False, odom: bool = True) -> dict:
    """A drive log: n frames per camera at 25 Hz, a command ``lag_ns`` before each instant.

    Returns the truth: {"images": {camera: (n, h, w, 3)}, "stamps": (n,), "angles": (n,)}.
    """
    imgs = {cam: frames(n, h, w, seed + k, smooth) for k, cam in enumerate(cameras)}
    stamps = T0 + PERIOD * np.arange(n, dtype=np.int64)
    angles = np.linspace(-0.3, 0.5, n).astype(np.float32)
    with DriveLogWriter(path, fmt, compressed=compressed) as wr:
        for i in range(n):
            wr.write_steering(int(stamps[i] - lag_ns), float(angles[i]), config.SPEED_LOW)
            for cam in cameras:
                wr.write_image(cam, int(stamps[i]), imgs[cam][i])
            if odom:
                wr.write_odom(int(stamps[i]), 0.1 * i, 0.0, 0.01 * i, 0.6, 0.0, 0.1)
    return {"images": imgs, "stamps": stamps, "angles": angles}


def make_real_folder(root: Path, n: int = 6, cameras=("left", "right"), quirk: bool = False,
                     size: int = 32, seed: int = 0, name: str = "data_02_15_14_37_04_x") -> Path:
    """A folder laid out like the authors' real data (CSV + JPEGs), n frames per camera.

    quirk=True writes the files as ``*_resized.jpg`` and names them without the suffix in the
    CSV (the cnn folder's mismatch); one-camera folders carry no lens suffix, like that folder.
    """
    folder = root / name
    folder.mkdir(parents=True)
    imgs = frames(n * len(cameras), size, size, seed, smooth=True)
    rows = []
    for i in range(n):
        for k, cam in enumerate(cameras):
            ms = 40 * i + 3 * k
            stem = f"02_15_14_37_{6 + ms // 1000:02d}_{ms % 1000:03d}"
            if len(cameras) > 1:
                stem += f"_{cam}"
            disk = f"{stem}_resized.jpg" if quirk else f"{stem}.jpg"
            ok, buf = cv2.imencode(".jpg", imgs[i * len(cameras) + k])
            (folder / disk).write_bytes(buf.tobytes())
            rows.append(f"{stem}.jpg,{0.1 * i - 0.2 + 0.01 * k:.6f},0.600000023842")
    (folder / f"{name}.csv").write_text("\n".join(rows) + "\n")
    return folder


def make_log(n: int = 10, cameras=("left",), h: int = 224, w: int = 224, run: str = "run",
             gaps=(), seed: int = 0, source: str | None = None) -> DriveLog:
    """A DriveLog built in memory: n frames per camera at 25 Hz; ``gaps``: frame numbers after
    which 5 frame periods are skipped."""
    stamps = T0 + PERIOD * np.arange(n, dtype=np.int64)
    for g in gaps:
        stamps[g + 1:] += 5 * PERIOD
    imgs = np.concatenate([frames(n, h, w, seed + k) for k, _ in enumerate(cameras)])
    return DriveLog(images=imgs,
                    steering=np.tile(np.linspace(-0.5, 0.5, n).astype(np.float32), len(cameras)),
                    stamps_ns=np.tile(stamps, len(cameras)),
                    camera=np.repeat(np.array(cameras), n), source=Path(source or f"/logs/{run}"),
                    image_topics=(), steering_topic=None, n_unpaired=0, run=run)


# Bad input: each case is (path, kwargs of read_drive_log, pattern of the BagError)
def _damage(path, how):
    f = storage_file(path)
    data = f.read_bytes()
    f.write_bytes({"truncated": data[: len(data) // 2], "empty": b"",
                   "random": np.random.default_rng(0).bytes(4096)}[how])
    return f


def bad_bag(tmp_path, case):
    """Make the bad input of ``case``; return (path, kwargs of read_drive_log, error pattern)."""
    fmt = "sqlite3"
    if ":" in case:
        case, fmt = case.split(":")
    path = bag_path(tmp_path, fmt)
    if case in ("truncated", "empty", "random"):
        write_log(path, fmt, n=4)
        return path, {}, _damage(path, case).name  # the message names the damaged file
    if case == "no_bag":
        path.mkdir()
        (path / "notes.txt").write_text("hello")
        return path, {}, "no bag in this folder"
    if case == "missing_topic":
        write_log(path, fmt, n=3)
        return path, {"image_topic": "/camera/nope"}, "no topic '/camera/nope'"
    if case == "missing_steering":
        with DriveLogWriter(path, fmt) as w:
            w.write_image("left", T0, frames(1, 4, 4)[0])
        return path, {}, "no steering topic"
    if case == "ambiguous":
        write_log(path, fmt, n=3, cameras=("left", "right"))
        return path, {}, "2 image topics.*" + config.TOPIC_LEFT + ".*" + config.TOPIC_RIGHT
    if case == "zero_paired":
        with DriveLogWriter(path, fmt) as w:
            for i, img in enumerate(frames(3, 4, 4)):
                w.write_image("left", T0 + i * PERIOD, img)
            w.write_steering(T0 + 10 * PERIOD, 0.0, 0.6)  # every command after every image
        return path, {}, "no image could be paired"
    if case == "encoding":
        with DriveLogWriter(path, fmt) as w:
            msg = w.image_msg(T0, frames(1, 4, 4)[0])
            msg.encoding = "16UC1"
            w.write_message(config.TOPIC_LEFT, IMAGE_TYPE, T0, msg)
            w.write_steering(T0, 0.0, 0.6)
        return path, {}, "unknown image encoding '16UC1'"
    if case == "jpeg_format":
        with DriveLogWriter(path, fmt) as w:
            msg = w.image_msg(T0, frames(1, 4, 4)[0])
            comp = w.typestore.types[COMPRESSED_TYPE](header=msg.header, format="tiff",
                                                      data=np.zeros(8, np.uint8))
            w.write_message(config.TOPIC_LEFT + "/compressed", COMPRESSED_TYPE, T0, comp)
            w.write_steering(T0, 0.0, 0.6)
        return path, {}, "unknown image format 'tiff'"
    if case == "bad_jpeg":
        with DriveLogWriter(path, fmt) as w:
            w.write_compressed("left", T0, b"\xff\xd8 not really a jpeg", "jpeg")
            w.write_steering(T0, 0.0, 0.6)
        return path, {}, "cannot be decoded"
    if case == "short_data":
        with DriveLogWriter(path, fmt) as w:
            msg = w.image_msg(T0, frames(1, 4, 4)[0])
            msg.data = msg.data[:-5]
            w.write_message(config.TOPIC_LEFT, IMAGE_TYPE, T0, msg)
            w.write_steering(T0, 0.0, 0.6)
        return path, {}, "bad bgr8 image"
    if case in ("nan", "inf"):
        with DriveLogWriter(path, fmt) as w:
            w.write_steering(T0, 0.0, 0.6)
            w.write_image("left", T0, frames(1, 4, 4)[0])
            w.write_message(config.TOPIC_STEER, STEERING_TYPE, T0 + 1,
                            w.steering_msg(T0 + 1, float(case), 0.6))
        return path, {}, f"steering command 1 .*steering {float(case)} is not finite"
    if case == "mixed_sizes":
        with DriveLogWriter(path, fmt) as w:
            w.write_steering(T0, 0.0, 0.6)
            w.write_image("left", T0, frames(1, 4, 4)[0])
            w.write_image("left", T0 + 1, frames(1, 4, 6)[0])
        return path, {}, "mixed sizes"
    if case == "qos":
        write_log(path, fmt, n=3)
        meta = path / "metadata.yaml"
        key = f"name: {config.TOPIC_LEFT}\n      offered_qos_profiles: []"
        qos = ("offered_qos_profiles:\n      - {history: keep_last, depth: 1, reliability: "
               "best_effort, durability: volatile, deadline: {sec: 0, nsec: 0}, lifespan: "
               "{sec: 0, nsec: 0}, liveliness: automatic, liveliness_lease_duration: "
               "{sec: 0, nsec: 0}, avoid_ros_namespace_conventions: false}")
        assert key in meta.read_text()
        meta.write_text(meta.read_text().replace(key, f"name: {config.TOPIC_LEFT}\n      {qos}"))
        return path, {}, "counts 3 messages but 0 could be read"
    raise AssertionError(case)


BAD_CASES = ([f"{c}:{f}" for c in ("truncated", "empty", "random") for f in FORMATS]
             + ["no_bag", "missing_topic", "missing_topic:ros1", "missing_steering", "ambiguous",
                "ambiguous:mcap", "zero_paired", "zero_paired:ros1", "encoding", "encoding:ros1",
                "jpeg_format", "bad_jpeg", "short_data", "nan", "inf:mcap", "mixed_sizes",
                "mixed_sizes:ros1", "qos", "qos:mcap"])


# --------------------------------------------------------------------------------------------
# Models and frames of the training, checkpoint, lane and PD tests
# --------------------------------------------------------------------------------------------
HW = (8, 10)
"""Frame size of TinyNet's inputs."""


class TinyNet(nn.Module):
    """(B, T, 3, H, W) -> (B,): a 1x1 conv per frame, mean pool, dropout, linear over T."""

    def __init__(self, seq_len: int = 2):
        super().__init__()
        self.seq_len = seq_len
        self.conv = nn.Conv2d(3, 4, 1)
        self.drop = nn.Dropout(0.2)
        self.head = nn.Linear(4 * seq_len, 1)

    def forward(self, x):
        b, t = x.shape[:2]
        f = torch.relu(self.conv(x.flatten(0, 1))).mean(dim=(2, 3)).reshape(b, t * 4)
        return self.head(self.drop(f)).reshape(b)


def make_wide_log(n=12, camera="left", run="r", seed=0, labels=None,
                  hw=(config.FRAME_H, config.FRAME_W)):
    """A DriveLog of ``n`` random-ish blocky 640x360 frames at 25 Hz (stamps from 0)."""
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, (n, 8, 8, 3), dtype=np.uint8)
    images = np.stack([np.kron(b, np.ones((hw[0] // 8, hw[1] // 8, 1), np.uint8)) for b in base])
    images = np.clip(images.astype(np.int16) + rng.integers(-20, 21, images.shape),
                     0, 255).astype(np.uint8)
    steer = rng.uniform(-0.3, 0.3, n).astype(np.float32) if labels is None else np.float32(labels)
    return DriveLog(images=images, steering=steer,
                    stamps_ns=np.arange(n, dtype=np.int64) * 40_000_000,
                    camera=np.full(n, camera), source=Path(f"/fake/{run}"), run=run)


TAPE = (110, 40, 200)
"""BGR red tape with B > G: OpenCV hue ~165, inside the authors' range."""


def grey_frame(h: int = config.FRAME_H, w: int = config.FRAME_W) -> np.ndarray:
    """A uniform grey (h, w, 3) uint8 floor."""
    return np.full((h, w, 3), 128, np.uint8)


def stripe(img: np.ndarray, x0: int, x1: int, y0: int, y1: int, color=TAPE) -> np.ndarray:
    """Paint columns [x0, x1) of rows [y0, y1) in ``color``; returns img."""
    img[y0:y1, x0:x1] = color
    return img


def thread_counts(_job=None) -> tuple[int, int]:
    """(OpenCV threads, torch threads) of the process that runs it (a job for executor tests)."""
    import cv2
    import torch

    return cv2.getNumThreads(), torch.get_num_threads()


def worker_pid(_job=None) -> int:
    """The process id of the process that runs it (a job for executor tests)."""
    import os

    return os.getpid()

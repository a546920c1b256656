"""The one drive-log type (:class:`DriveLog`), the pairing rule, and what every reader shares.

Pairing rule (the "latest value" recorder of the real car): every image is labelled with the
latest steering command whose header stamp is at or before the image's header stamp, provided
that command is at most ``max_skew_s`` older than the image; among commands with equal stamps
the last one recorded wins. Images without such a command are dropped and counted
(``DriveLog.n_unpaired``).

Also here: the formats and message types of the bags (topics come from :mod:`lib.config`), the
rosbags typestore with ackermann_msgs, the classification of a path (:func:`log_format`), and
the thread pool of JPEG decoding. Routing a path to its reader is :func:`lib.data.sources.open_log`.
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from lib.errors import BagError
from lib.progress import interactive, tqdm

IMAGE_TYPE = "sensor_msgs/msg/Image"
"""Raw image message type."""
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"
"""Compressed (JPEG / PNG) image message type."""
IMAGE_TYPES = (IMAGE_TYPE, COMPRESSED_TYPE)
"""Message types a camera topic may carry."""
STEERING_TYPE = "ackermann_msgs/msg/AckermannDriveStamped"
"""Steering command message type."""
ODOM_TYPE = "nav_msgs/msg/Odometry"
"""Ground-truth odometry message type (simulator only)."""
ACKERMANN_MD5 = "1fd5d7f58889cefd44d29f6653240d0c"
"""ROS1 md5 of ackermann_msgs/AckermannDriveStamped."""
FORMATS = ("sqlite3", "mcap", "ros1")
"""Bag formats the writer produces and the reader reads."""
LOG_FORMATS = (*FORMATS, "real")
"""Every drive-log format: the bags, and the authors' real CSV + JPEG folders."""
RAW_ENCODINGS = {"bgr8": 3, "rgb8": 3, "mono8": 1, "bgra8": 4, "rgba8": 4}
"""Supported raw image encodings and their channel counts."""
COMPRESSED_FORMATS = ("jpeg", "jpg", "png")
"""Words of a CompressedImage ``format`` field that the reader decodes."""
JPEG_QUALITY = 90
"""JPEG quality of the writer's compressed images."""
CAMERAS = ("both", "left", "right")
"""Lens choices of the readers: "both" keeps every camera of a log."""
MAX_ABS_STEERING = math.pi / 2
"""Largest |steering label| a reader accepts, rad (the car's limit is 0.34; raw labels of the
authors reach 0.8): beyond it a label is garbage (e.g. 1e308, +inf once in float32)."""
MAX_ABS_SPEED = 50.0
"""Largest |speed| a reader accepts, m/s (the 1/10 car drives at 0.6 - 2 m/s)."""

# The .msg texts of ackermann_msgs (ROS1 and ROS2 share them; comments dropped).
ACKERMANN_DRIVE_MSG = """\
float32 steering_angle
float32 steering_angle_velocity
float32 speed
float32 acceleration
float32 jerk
"""
ACKERMANN_DRIVE_STAMPED_MSG = """\
Header header
AckermannDrive drive
"""


def why(exc: BaseException) -> str:
    """One line describing an exception raised by a library."""
    text = " ".join(str(exc).split()) or "no details"
    return f"{type(exc).__name__}: {text[:200]}"


def label_problem(angle: float, speed: float) -> str:
    """What is wrong with a steering label (rad) and speed (m/s); "" when both are usable."""
    if not math.isfinite(angle):
        return f"steering {angle} is not finite"
    if not math.isfinite(speed):
        return f"speed {speed} is not finite"
    if abs(angle) > MAX_ABS_STEERING:
        return f"steering {angle!r} rad is beyond +-{MAX_ABS_STEERING:.4f} rad"
    if abs(speed) > MAX_ABS_SPEED:
        return f"speed {speed!r} m/s is beyond +-{MAX_ABS_SPEED} m/s"
    return ""


def default_threads() -> int:
    """Threads for JPEG decoding and resizing: up to 4, never more than the CPUs."""
    return max(1, min(4, os.cpu_count() or 1))


def progress_bar(progress: bool, **kwargs):
    """A tqdm bar of the data readers: drawn only on a terminal, and only after 0.5 s.

    Off a terminal (CI logs, pipes, captured stderr) it is silent, and an error raised before
    its first redraw leaves no bar fragment on stderr.
    """
    return tqdm(disable=not (progress and interactive()), leave=False, delay=0.5, **kwargs)


def parallel_map(fn: Callable, items: Sequence, threads: int | None = None, desc: str = "",
                 progress: bool = False) -> list:
    """``[fn(x) for x in items]`` on a thread pool (OpenCV releases the GIL), in order."""
    threads = threads or default_threads()
    pool = ThreadPoolExecutor(threads) if threads > 1 and len(items) >= 16 else None
    with pool or nullcontext():
        results = pool.map(fn, items) if pool else map(fn, items)
        with progress_bar(progress, total=len(items), desc=desc) as bar:
            out = []
            for r in results:
                out.append(r)
                bar.update()
            return out


@lru_cache(maxsize=2)
def typestore(ros1: bool = False):
    """The rosbags typestore (ROS1 Noetic or ROS2 Humble) with ackermann_msgs registered."""
    # lazy: rosbags is heavy and only bag reading / writing needs it
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    types = {}
    types.update(get_types_from_msg(ACKERMANN_DRIVE_MSG, "ackermann_msgs/msg/AckermannDrive"))
    types.update(get_types_from_msg(ACKERMANN_DRIVE_STAMPED_MSG, STEERING_TYPE))
    store.register(types)
    if ros1 and (md5 := store.generate_msgdef(STEERING_TYPE)[1]) != ACKERMANN_MD5:
        raise RuntimeError(f"AckermannDriveStamped md5 {md5} != {ACKERMANN_MD5}")
    return store


def camera_of_topic(topic: str) -> str:
    """``"left"`` or ``"right"`` when a segment of the topic says so, else the topic itself."""
    parts = set(topic.strip("/").split("/"))
    if "left" in parts and "right" not in parts:
        return "left"
    if "right" in parts and "left" not in parts:
        return "right"
    return topic


def log_format(path) -> str:
    """``"ros1"``, ``"sqlite3"``, ``"mcap"`` or ``"real"`` (CSV + JPEG folder); else BagError.

    Looks at names only (no file is opened).
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or folder")
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            names = {p.suffix for p in path.iterdir()}
            return "mcap" if ".mcap" in names and ".db3" not in names else "sqlite3"
        if any(path.glob("*.csv")):
            return "real"
        bags = sorted(p.name for p in path.glob("*.bag"))
        hint = f" (it holds {', '.join(bags[:3])}: pass the file)" if bags else ""
        raise BagError(f"{path}: no bag in this folder: no metadata.yaml of a ROS2 bag, "
                       f"no CSV of a real folder{hint}")
    if path.suffix == ".bag":
        return "ros1"
    if path.suffix in (".db3", ".mcap"):
        raise BagError(f"{path}: a ROS2 storage file; pass the bag folder that holds it "
                       "and its metadata.yaml")
    raise BagError(f"{path}: not a bag: expected a ROS1 .bag file, a ROS2 bag folder or a "
                   "real CSV + JPEG folder")


def pair_latest(image_stamps_ns: np.ndarray, steer_stamps_ns: np.ndarray,
                max_skew_ns: int) -> np.ndarray:
    """Index of each image's command: the latest with stamp <= the image's, within the skew.

    image_stamps_ns (N,) int64, steer_stamps_ns (K,) int64 in recording order -> (N,) int64
    indices into steer_stamps_ns, -1 where no command qualifies. Ties: the last recorded wins.
    """
    image_stamps_ns = np.asarray(image_stamps_ns, np.int64)
    steer = np.asarray(steer_stamps_ns, np.int64)
    if steer.size == 0:
        return np.full(image_stamps_ns.shape, -1, np.int64)
    order = np.argsort(steer, kind="stable")
    k = np.searchsorted(steer[order], image_stamps_ns, side="right") - 1
    kc = np.clip(k, 0, None)
    ok = (k >= 0) & (image_stamps_ns - steer[order][kc] <= max_skew_ns)
    return np.where(ok, order[kc], -1)


@dataclass
class DriveLog:
    """Images paired with steering labels, from one bag or real folder."""

    images: np.ndarray
    """(N, H, W, 3) uint8 BGR, sorted by (camera, stamp); writable (a fresh array)."""
    steering: np.ndarray
    """(N,) float32 rad, + = left, NOT saturated (raw labels)."""
    stamps_ns: np.ndarray
    """(N,) int64 header stamps of the images, ns."""
    camera: np.ndarray
    """(N,) str: "left" | "right" (or the topic name when unknown)."""
    source: Path
    """The bag or folder it came from."""
    image_topics: tuple = ()
    """Image topics read (empty for a real folder)."""
    steering_topic: str | None = None
    """Steering topic read (None for a real folder)."""
    n_unpaired: int = 0
    """Images dropped for want of a command within max_skew_s."""
    run: str = ""
    """Name of the recording (bag / folder stem)."""
    n_renamed: int = 0
    """Real folders: CSV names found on disk only under their ``_resized`` name."""
    speed: np.ndarray | None = None
    """(N,) float32 commanded speed, m/s, when recorded."""

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])

    def select(self, keep: np.ndarray) -> "DriveLog":
        """The log restricted to frames ``keep`` (a boolean mask or an index array)."""
        take = (lambda a: a if a is None else a[keep])
        return replace(self, images=self.images[keep], steering=self.steering[keep],
                       stamps_ns=self.stamps_ns[keep], camera=self.camera[keep],
                       speed=take(self.speed))

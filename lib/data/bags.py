"""Drive logs in bags (ROS1 .bag, ROS2 sqlite3 / mcap): read images paired with steering; write.

Pairing rule (the "latest value" recorder of the real car): every image is labelled with the
latest steering command whose header stamp is at or before the image's header stamp, provided
that command is at most ``max_skew_s`` older than the image; among commands with equal stamps
the last one recorded wins. Images without such a command are dropped and counted
(``DriveLog.n_unpaired``).

Every failure of rosbags, sqlite, mcap or the codecs on a bad file is re-raised as a
:class:`~lib.errors.BagError` naming the file; nothing else escapes the readers.
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Callable, Iterable, Sequence

import cv2
import numpy as np
from lib.progress import tqdm

from lib import config
from lib.errors import BagError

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
RAW_ENCODINGS = {"bgr8": 3, "rgb8": 3, "mono8": 1, "bgra8": 4, "rgba8": 4}
"""Supported raw image encodings and their channel counts."""
COMPRESSED_FORMATS = ("jpeg", "jpg", "png")
"""Words of a CompressedImage ``format`` field that the reader decodes."""
JPEG_QUALITY = 90
"""JPEG quality of the writer's compressed images."""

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


def _why(exc: BaseException) -> str:
    """One line describing an exception raised by a library."""
    text = " ".join(str(exc).split()) or "no details"
    return f"{type(exc).__name__}: {text[:200]}"


def default_threads() -> int:
    """Threads for JPEG decoding and resizing: up to 4, never more than the CPUs."""
    return max(1, min(4, os.cpu_count() or 1))


def parallel_map(fn: Callable, items: Sequence, threads: int | None = None, desc: str = "",
                 progress: bool = False) -> list:
    """``[fn(x) for x in items]`` on a thread pool (OpenCV releases the GIL), in order."""
    threads = threads or default_threads()
    pool = ThreadPoolExecutor(threads) if threads > 1 and len(items) >= 16 else None
    with pool or nullcontext():
        results = pool.map(fn, items) if pool else map(fn, items)
        return list(tqdm(results, total=len(items), desc=desc, disable=not progress, leave=False))


@lru_cache(maxsize=2)
def typestore(ros1: bool = False):
    """The rosbags typestore (ROS1 Noetic or ROS2 Humble) with ackermann_msgs registered."""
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


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------
def bag_format(path: Path) -> str:
    """``"ros1"``, ``"sqlite3"``, ``"mcap"`` or ``"real"`` (CSV + JPEG folder); else BagError."""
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


class _Reader:
    """AnyReader whose every failure is a BagError naming the bag."""

    def __init__(self, path: Path, fmt: str):
        from rosbags.highlevel import AnyReader

        self.path, self.fmt = path, fmt
        self.where = str(path)
        if path.is_dir():  # name the storage files too: rosbags' messages often do not
            files = sorted(p.name for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
            self.where += f" ({', '.join(files) or 'no storage file'})"
        try:
            self.reader = AnyReader([path], default_typestore=typestore(False))
            self.reader.open()
            self.topics = self.reader.topics
            self.duration_ns = self.reader.duration if self.reader.message_count else 0
        except Exception as exc:  # rosbags, sqlite, mcap, yaml, struct, UnicodeDecodeError...
            raise BagError(f"{self.where}: cannot open {fmt} bag: {_why(exc)}") from None

    def close(self) -> None:
        try:
            self.reader.close()
        except Exception:  # noqa: BLE001 - closing a broken bag must not mask the first error
            pass

    def messages(self, topics: Iterable[str]):
        """(topic, msgtype, log time ns, message) for ``topics``; never reads unfiltered."""
        wanted = set(topics)
        conns = [c for c in self.reader.connections if c.topic in wanted]
        if not conns:  # AnyReader.messages(connections=[]) would read everything
            raise BagError(f"{self.path}: no connection for topics {sorted(wanted)}")
        it = self.reader.messages(connections=conns)
        store = self.reader.typestore
        while True:
            try:
                conn, t, raw = next(it)
                msg = (store.deserialize_cdr(memoryview(raw), conn.msgtype) if self.reader.is2
                       else store.deserialize_ros1(raw, conn.msgtype))  # views, no copy
            except StopIteration:
                return
            except Exception as exc:
                raise BagError(f"{self.where}: cannot read messages: {_why(exc)}") from None
            yield conn.topic, conn.msgtype, t, msg


ALL_TOPICS = "*"
"""``image_topic`` value meaning every image topic of the bag (used by :func:`bag_info`)."""


def _choose(path: Path, topics: dict, asked, types: tuple, what: str, arg: str) -> list[str]:
    """The topics to read: ``asked`` checked against the bag, or the one topic of ``types``."""
    fits = sorted(n for n, info in topics.items() if info.msgtype in types)
    if asked == ALL_TOPICS and fits:
        return fits
    if asked is None or asked == ALL_TOPICS:
        if len(fits) == 1:
            return fits
        listing = ", ".join(f"{n} ({i.msgtype})" for n, i in sorted(topics.items())) or "none"
        if not fits:
            raise BagError(f"{path}: no {what} topic ({' or '.join(types)}); topics: {listing}")
        raise BagError(f"{path}: {len(fits)} {what} topics, pass {arg}= one of: {', '.join(fits)}")
    chosen = []
    for name in [asked] if isinstance(asked, str) else list(asked):
        if name not in topics and f"{name}/compressed" in fits:
            name = f"{name}/compressed"  # the compressed twin of a raw topic name
        if name not in topics:
            raise BagError(f"{path}: no topic {name!r}; {what} topics: {', '.join(fits) or 'none'}")
        if topics[name].msgtype not in types:
            raise BagError(f"{path}: topic {name!r} is {topics[name].msgtype}, "
                           f"not {' or '.join(types)}")
        if name not in chosen:
            chosen.append(name)
    if not chosen:
        raise BagError(f"{path}: empty list of {what} topics")
    return chosen


def _image_info(msg, msgtype: str, path: Path, topic: str) -> tuple[int, int, str]:
    """(height, width, kind) of an image message, checked; (0, 0, kind) when compressed."""
    try:
        if msgtype == COMPRESSED_TYPE:
            fmt = str(msg.format).lower()
            if not any(word in fmt for word in COMPRESSED_FORMATS):
                raise BagError(f"{path}: {topic}: unknown image format {msg.format!r} "
                               f"(supported: {', '.join(COMPRESSED_FORMATS)})")
            return 0, 0, "compressed"
        enc = str(msg.encoding).lower()
        if enc not in RAW_ENCODINGS:
            raise BagError(f"{path}: {topic}: unknown image encoding {msg.encoding!r} "
                           f"(supported: {', '.join(RAW_ENCODINGS)})")
        h, w, step, n = int(msg.height), int(msg.width), int(msg.step), len(msg.data)
    except AttributeError as exc:
        raise BagError(f"{path}: {topic}: not a {msgtype} message: {_why(exc)}") from None
    if h <= 0 or w <= 0 or step < w * RAW_ENCODINGS[enc] or n < h * step:
        raise BagError(f"{path}: {topic}: bad {enc} image {w}x{h} with step {step} and {n} bytes")
    return h, w, enc


def _decode(msg, kind: str) -> np.ndarray | None:
    """(H, W, 3) uint8 BGR of an image message (a view of it when bgr8); None if undecodable."""
    if kind == "compressed":
        buf = np.asarray(msg.data, np.uint8)
        return cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
    h, w, step, ch = int(msg.height), int(msg.width), int(msg.step), RAW_ENCODINGS[kind]
    a = np.asarray(msg.data[: h * step]).reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    if kind == "bgr8":
        return a
    if kind == "rgb8":
        return a[..., ::-1]
    if kind == "mono8":
        return np.repeat(a, 3, axis=2)
    return a[..., :3] if kind == "bgra8" else a[..., 2::-1]


def _stamp(msg) -> int:
    """Header stamp of a message, ns."""
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _permute_in_place(buf: np.ndarray, rows: np.ndarray) -> None:
    """Reorder ``buf`` so that ``buf[j]`` holds the old ``buf[rows[j]]`` for j < len(rows).

    One frame copy per moved frame, in memory already touched (no second full-size array).
    """
    n = len(buf)
    perm = np.concatenate([rows, np.setdiff1d(np.arange(n), rows, assume_unique=True)])
    done = perm == np.arange(n)
    tmp = np.empty_like(buf[0])
    for start in np.flatnonzero(~done):
        if done[start]:
            continue
        tmp[...] = buf[start]
        j = start
        while True:
            done[j] = True
            nxt = perm[j]
            if nxt == start:
                buf[j] = tmp
                break
            buf[j] = buf[nxt]
            j = nxt


@dataclass
class _Read:
    """What one pass over a bag found: every image message, the commands, the pairing."""

    fmt: str
    topics: dict                   # name -> rosbags TopicInfo
    duration_ns: int
    image_topics: list
    steering_topic: str
    img_topic: np.ndarray          # (M,) index into image_topics, in arrival order
    img_stamp: np.ndarray          # (M,) int64 header stamps
    steer_angle: np.ndarray        # (K,) float64 rad
    steer_speed: np.ndarray        # (K,) float64 m/s
    rows: np.ndarray               # (N,) arrival indices of paired images, (camera, stamp) order
    cmd: np.ndarray                # (N,) index of each paired image's command
    images: np.ndarray             # (N, H, W, 3) uint8, or (1, H, W, 3) scratch when not kept

    def cameras(self) -> np.ndarray:
        """(M,) camera name of every image message."""
        return np.array([camera_of_topic(t) for t in self.image_topics])[self.img_topic]


def _read(path: Path, fmt: str, image_topic, steering_topic, max_skew_s: float,
          keep: bool = True, threads: int | None = None, progress: bool = False) -> _Read:
    """Read, check, pair and decode a bag in one streaming pass.

    Raw images are copied as they arrive into one buffer (in arrival order, sized from the
    bag's message counts) and reordered in place afterwards; compressed ones are kept encoded
    and decoded on a thread pool into their final slots. ``keep=False`` checks every image but
    keeps none (for :func:`bag_info`).
    """
    try:
        skew_ns = int(round(float(max_skew_s) * 1e9))
    except (TypeError, ValueError, OverflowError):
        skew_ns = -1
    if skew_ns < 0:
        raise BagError(f"{path}: max_skew_s={max_skew_s!r}: expected a finite number >= 0")
    reader, bar = _Reader(path, fmt), None
    try:
        topics = reader.topics
        names = _choose(path, topics, image_topic, IMAGE_TYPES, "image", "image_topic")
        steer = _choose(path, topics, steering_topic, (STEERING_TYPE,), "steering",
                        "steering_topic")
        if len(steer) != 1:
            raise BagError(f"{path}: pass one steering topic, not {len(steer)}")
        which = {name: i for i, name in enumerate(names)}
        capacity = sum(max(topics[n].msgcount, 0) for n in names)
        a_topic, a_stamp, s_stamp, s_angle, s_speed = [], [], [], [], []
        encoded: dict[int, object] = {}   # arrival index -> compressed message
        first: dict = {}                  # shape and topic of the first image
        buf = None
        counts: Counter = Counter()
        bar = tqdm(total=capacity + topics[steer[0]].msgcount, desc=f"read {path.name}",
                   disable=not progress, leave=False)
        for topic, msgtype, _t, msg in reader.messages(names + steer):
            counts[topic] += 1
            bar.update()
            if topic not in which:
                try:
                    s_stamp.append(_stamp(msg))
                    s_angle.append(float(msg.drive.steering_angle))
                    s_speed.append(float(msg.drive.speed))
                except AttributeError as exc:
                    raise BagError(f"{path}: {topic}: not an {STEERING_TYPE}: "
                                   f"{_why(exc)}") from None
                continue
            h, w, kind = _image_info(msg, msgtype, path, topic)
            i = len(a_stamp)
            if i >= capacity:
                raise BagError(f"{path}: topic {topic}: more messages than the bag's metadata "
                               f"counts ({topics[topic].msgcount})")
            try:
                a_stamp.append(_stamp(msg))
            except AttributeError as exc:
                raise BagError(f"{path}: {topic}: message without a header: {_why(exc)}") from None
            a_topic.append(which[topic])
            if kind == "compressed":
                encoded[i] = msg
                if first:
                    continue
                img = _decode_checked(msg, path, topic, a_stamp[-1])
                h, w = img.shape[:2]
            if not first:
                first.update(shape=(h, w, 3), topic=topic)
            elif (h, w, 3) != first["shape"]:
                _mixed(path, first, topic, a_stamp[-1], (h, w))
            if kind != "compressed":
                if buf is None:
                    buf = np.empty((capacity if keep else 1, h, w, 3), np.uint8)
                buf[i if keep else 0] = _decode(msg, kind)
    finally:
        reader.close()
        if bar is not None:
            bar.close()
    for name in names + steer:  # rosbags reads 0 messages silently on a QoS mismatch
        expected, got = topics[name].msgcount, counts[name]
        if expected <= 0 and got == 0:
            raise BagError(f"{path}: topic {name} has no messages")
        if got != expected:
            raise BagError(f"{path}: topic {name}: the bag's metadata counts {expected} messages "
                           f"but {got} could be read (QoS profiles or types in metadata.yaml "
                           "that differ from the storage file?)")
    angle = np.asarray(s_angle, np.float64)
    if not np.all(np.isfinite(angle)):
        k = int(np.flatnonzero(~np.isfinite(angle))[0])
        raise BagError(f"{path}: {steer[0]}: steering command {k} (stamp {s_stamp[k]} ns) is "
                       f"{angle[k]}, not a finite angle")
    img_topic, img_stamp = np.asarray(a_topic, np.int64), np.asarray(a_stamp, np.int64)
    steer_stamp = np.asarray(s_stamp, np.int64)
    cmd = pair_latest(img_stamp, steer_stamp, skew_ns)
    kept = np.flatnonzero(cmd >= 0)
    if kept.size == 0:
        def span(a):
            return f"[{a.min() / 1e9:.3f}, {a.max() / 1e9:.3f}] s" if a.size else "none"
        raise BagError(f"{path}: no image could be paired with a steering command at or before "
                       f"it within {max_skew_s} s: image stamps {span(img_stamp)}, steering "
                       f"stamps {span(steer_stamp)}")
    cams = np.array([camera_of_topic(t) for t in names])[img_topic[kept]]
    rows = kept[np.lexsort((img_stamp[kept], cams))]
    if not keep:
        images = buf if buf is not None else np.empty((1, *first["shape"]), np.uint8)
        targets = [(0, r) for r in rows if r in encoded]
    elif buf is None:
        images = np.empty((len(rows), *first["shape"]), np.uint8)
        targets = list(enumerate(rows))
    else:
        _permute_in_place(buf, rows)
        images = buf[: len(rows)]
        if len(rows) < len(buf) // 2:  # do not keep a mostly unused buffer alive
            images = images.copy()
        targets = [(j, r) for j, r in enumerate(rows) if r in encoded]

    def decode(target) -> None:
        j, r = target
        img = _decode_checked(encoded[r], path, names[img_topic[r]], img_stamp[r])
        if img.shape != first["shape"]:
            _mixed(path, first, names[img_topic[r]], img_stamp[r], img.shape[:2])
        images[j] = img

    parallel_map(decode, targets, threads, desc=f"decode {path.name}", progress=progress)
    return _Read(fmt, topics, reader.duration_ns, names, steer[0], img_topic, img_stamp, angle,
                 np.asarray(s_speed, np.float64), rows, cmd[rows], images)


def _decode_checked(msg, path: Path, topic: str, stamp: int) -> np.ndarray:
    """(H, W, 3) BGR of a compressed message; BagError when it does not decode."""
    img = _decode(msg, "compressed")
    if img is None:
        raise BagError(f"{path}: {topic}: image at stamp {stamp} ns cannot be decoded "
                       f"as {msg.format!r}")
    return img


def _mixed(path: Path, first: dict, topic: str, stamp: int, hw) -> None:
    """Raise the mixed-sizes BagError."""
    h0, w0 = first["shape"][:2]
    raise BagError(f"{path}: images of mixed sizes in one log: {first['topic']} is {w0}x{h0}, "
                   f"{topic} at stamp {stamp} ns is {hw[1]}x{hw[0]}")


def read_drive_log(path, image_topic=None, steering_topic=None, max_skew_s: float = 0.1, *,
                   threads: int | None = None, progress: bool = False) -> DriveLog:
    """Images paired with steering from a bag (ROS1 .bag, ROS2 sqlite3 / mcap) or a real folder.

    image_topic: None (the one image topic), a name, or a list (e.g. both ZED lenses); a raw
    name also finds its ``/compressed`` twin. steering_topic: None (the one
    AckermannDriveStamped topic) or a name. Pairing: see the module docstring. For a real folder
    image_topic may name the camera ("left" | "right" | "both"); the labels are its CSV's.
    Images are a fresh writable array (never rosbags' read-only buffers).
    """
    path = Path(path)
    fmt = bag_format(path)
    if fmt == "real":
        from lib.data.real import read_real_folder

        asked = [image_topic] if isinstance(image_topic, str) else list(image_topic or ["both"])
        cams = {t if t == "both" else camera_of_topic(t) for t in asked}  # a lens topic: its camera
        cam = cams.pop() if len(cams) == 1 else "both"
        return read_real_folder(path, camera=cam, threads=threads, progress=progress)
    r = _read(path, fmt, image_topic, steering_topic, max_skew_s, True, threads, progress)
    return DriveLog(images=r.images, steering=r.steer_angle[r.cmd].astype(np.float32),
                    stamps_ns=r.img_stamp[r.rows], camera=r.cameras()[r.rows], source=path,
                    image_topics=tuple(r.image_topics), steering_topic=r.steering_topic,
                    n_unpaired=len(r.img_stamp) - len(r.rows),
                    run=path.stem if fmt == "ros1" else path.name,
                    speed=r.steer_speed[r.cmd].astype(np.float32))


def bag_info(path, image_topic=None, steering_topic=None, max_skew_s: float = 0.1) -> dict:
    """A JSON-able description of a drive log: format, topics, types, counts, duration, pairing.

    image_topic None means every image topic. Every image is decoded once to check it (and then
    dropped), so the same bad input fails here as in :func:`read_drive_log`.
    """
    path = Path(path)
    fmt = bag_format(path)
    if fmt == "real":
        from lib.data.real import real_info

        return real_info(path)
    r = _read(path, fmt, ALL_TOPICS if image_topic is None else image_topic, steering_topic,
              max_skew_s, keep=False)
    cams = r.cameras()
    paired = np.zeros(len(cams), bool)
    paired[r.rows] = True
    return {
        "path": str(path), "format": fmt, "duration_s": r.duration_ns / 1e9,
        "topics": [{"name": n, "type": i.msgtype, "count": i.msgcount}
                   for n, i in sorted(r.topics.items())],
        "image_topics": list(r.image_topics), "steering_topic": r.steering_topic,
        "image_shape": list(r.images.shape[1:]), "images": int(len(cams)),
        "paired": int(paired.sum()), "unpaired": int((~paired).sum()), "max_skew_s": max_skew_s,
        "cameras": {str(c): {"paired": int(paired[cams == c].sum()),
                             "unpaired": int((~paired[cams == c]).sum())}
                    for c in sorted(set(cams))},
        "steering_range_rad": [float(r.steer_angle.min()), float(r.steer_angle.max())],
    }


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------
class DriveLogWriter:
    """Record a drive log (images, steering, odometry) as a ROS1 or ROS2 bag, atomically.

    Topics and types are those of docs/REFERENCE.md (topics). The bag is written inside a temporary folder
    next to ``path`` and moved to ``path`` when the writer closes cleanly; on an exception it is
    removed. An existing ``path`` is never overwritten.
    """

    def __init__(self, path, fmt: str = "sqlite3", compressed: bool = False,
                 jpeg_quality: int = JPEG_QUALITY):
        path = Path(path)
        if path.exists() or path.is_symlink():
            raise BagError(f"{path}: exists already; not overwriting it (remove it or choose "
                           "another name)")
        if fmt not in FORMATS:
            raise BagError(f"{path}: unknown bag format {fmt!r}; "
                           f"choose one of {', '.join(FORMATS)}")
        if fmt == "ros1" and path.suffix != ".bag":
            raise BagError(f"{path}: a ROS1 bag needs the .bag suffix")
        if fmt != "ros1" and path.suffix == ".bag":
            raise BagError(f"{path}: a ROS2 bag is a folder; do not give it the .bag suffix "
                           "(or write it with fmt='ros1')")
        self.path, self.fmt, self.compressed = path, fmt, bool(compressed)
        self.jpeg_quality = int(jpeg_quality)
        self.typestore = typestore(fmt == "ros1")
        self.counts: Counter = Counter()
        self._conns: dict = {}
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._tmpdir = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial",
                                                 dir=path.parent))
        except OSError as exc:
            raise BagError(f"{path}: cannot create a bag here: {_why(exc)}") from None
        tmp = self._tmpdir / path.name
        try:
            if fmt == "ros1":
                from rosbags.rosbag1 import Writer as Writer1

                self._writer = Writer1(tmp)
            else:
                from rosbags.rosbag2 import StoragePlugin, Writer as Writer2

                plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
                self._writer = Writer2(tmp, version=Writer2.VERSION_LATEST, storage_plugin=plugin)
            self._writer.open()
        except Exception as exc:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            raise BagError(f"{path}: cannot create {fmt} bag: {_why(exc)}") from None
        self._tmp = tmp

    # --- message builders (public so that tests can craft odd messages) ---
    def header(self, stamp_ns: int, frame_id: str):
        """A std_msgs/Header for ``stamp_ns``."""
        types = self.typestore.types
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        stamp = types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
        if self.fmt == "ros1":
            return types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame_id)
        return types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def image_msg(self, stamp_ns: int, image_bgr: np.ndarray, encoding: str = "bgr8",
                  frame_id: str = "camera"):
        """A sensor_msgs/Image of a (H, W, 3) uint8 BGR image, converted to ``encoding``."""
        conv = {"bgr8": None, "rgb8": cv2.COLOR_BGR2RGB, "mono8": cv2.COLOR_BGR2GRAY,
                "bgra8": cv2.COLOR_BGR2BGRA, "rgba8": cv2.COLOR_BGR2RGBA}
        if encoding not in conv:
            raise BagError(f"{self.path}: cannot write encoding {encoding!r}; "
                           f"choose one of {', '.join(conv)}")
        data = image_bgr if conv[encoding] is None else cv2.cvtColor(image_bgr, conv[encoding])
        data = np.ascontiguousarray(data)
        h, w = data.shape[:2]
        return self.typestore.types[IMAGE_TYPE](
            header=self.header(stamp_ns, frame_id), height=h, width=w, encoding=encoding,
            is_bigendian=0, step=w * RAW_ENCODINGS[encoding], data=data.reshape(-1))

    def steering_msg(self, stamp_ns: int, angle_rad: float, speed_mps: float):
        """An AckermannDriveStamped with steering_angle and speed set."""
        types = self.typestore.types
        drive = types["ackermann_msgs/msg/AckermannDrive"](
            steering_angle=float(angle_rad), steering_angle_velocity=0.0, speed=float(speed_mps),
            acceleration=0.0, jerk=0.0)
        return types[STEERING_TYPE](header=self.header(stamp_ns, "base_link"), drive=drive)

    # --- writing ---
    def write_message(self, topic: str, msgtype: str, stamp_ns: int, msg) -> None:
        """Serialise ``msg`` and write it on ``topic`` at log time ``stamp_ns``."""
        if not getattr(self, "_tmp", None):
            raise BagError(f"{self.path}: the writer is closed")
        if not (isinstance(stamp_ns, (int, np.integer)) and stamp_ns >= 0):
            raise BagError(f"{self.path}: {topic}: stamp {stamp_ns!r} is not an integer >= 0 ns")
        try:
            if (topic, msgtype) not in self._conns:
                self._conns[(topic, msgtype)] = self._writer.add_connection(
                    topic, msgtype, typestore=self.typestore)
            ser = (self.typestore.serialize_ros1 if self.fmt == "ros1"
                   else self.typestore.serialize_cdr)(msg, msgtype)
            self._writer.write(self._conns[(topic, msgtype)], int(stamp_ns), ser)
        except Exception as exc:  # rosbags, struct, disk full...
            raise BagError(f"{self.path}: cannot write a {msgtype} on {topic}: "
                           f"{_why(exc)}") from None
        self.counts[topic] += 1

    def _image_topic(self, camera: str, topic: str | None, compressed: bool) -> str:
        if topic is not None:
            return topic
        if camera not in ("left", "right"):
            raise BagError(f"{self.path}: camera {camera!r}: expected 'left' or 'right'")
        base = config.TOPIC_LEFT if camera == "left" else config.TOPIC_RIGHT
        return f"{base}/compressed" if compressed else base

    def write_image(self, camera: str, stamp_ns: int, image_bgr: np.ndarray, *,
                    encoding: str = "bgr8", topic: str | None = None) -> None:
        """Write a (H, W, 3) uint8 BGR frame of ``camera`` (JPEG CompressedImage if compressed)."""
        image_bgr = np.asarray(image_bgr)
        if image_bgr.dtype != np.uint8 or image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
            raise BagError(f"{self.path}: image of {image_bgr.dtype} {image_bgr.shape}: "
                           "expected (H, W, 3) uint8 BGR")
        if self.compressed:
            ok, buf = cv2.imencode(".jpg", image_bgr, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
            if not ok:
                raise BagError(f"{self.path}: JPEG encoding of a {image_bgr.shape} frame failed")
            return self.write_compressed(camera, stamp_ns, buf.tobytes(), "jpeg", topic=topic)
        frame = f"zed_{camera}_camera_optical_frame"
        self.write_message(self._image_topic(camera, topic, False), IMAGE_TYPE, stamp_ns,
                           self.image_msg(stamp_ns, image_bgr, encoding, frame))

    def write_compressed(self, camera: str, stamp_ns: int, data: bytes, fmt: str = "jpeg", *,
                         topic: str | None = None) -> None:
        """Write already compressed image bytes (JPEG or PNG) as a CompressedImage."""
        fmt_field = {"jpeg": "bgr8; jpeg compressed bgr8", "png": "bgr8; png compressed bgr8"}
        if fmt not in fmt_field:
            raise BagError(f"{self.path}: compressed format {fmt!r}: expected 'jpeg' or 'png'")
        msg = self.typestore.types[COMPRESSED_TYPE](
            header=self.header(stamp_ns, f"zed_{camera}_camera_optical_frame"),
            format=fmt_field[fmt], data=np.frombuffer(data, np.uint8))
        self.write_message(self._image_topic(camera, topic, True), COMPRESSED_TYPE, stamp_ns, msg)

    def write_steering(self, stamp_ns: int, angle_rad: float, speed_mps: float) -> None:
        """Write a steering command (rad, + = left) and speed (m/s)."""
        if not (math.isfinite(angle_rad) and math.isfinite(speed_mps)):
            raise BagError(f"{self.path}: steering {angle_rad} rad / speed {speed_mps} m/s at "
                           f"{stamp_ns} ns: not finite")
        self.write_message(config.TOPIC_STEER, STEERING_TYPE, stamp_ns,
                           self.steering_msg(stamp_ns, angle_rad, speed_mps))

    def write_odom(self, stamp_ns: int, x: float, y: float, yaw: float, vx: float, vy: float,
                   yaw_rate: float) -> None:
        """Write the true pose (m, rad) and velocity (m/s, rad/s; body frame) as Odometry."""
        t = self.typestore.types
        vec = t["geometry_msgs/msg/Vector3"]
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))
        twist = t["geometry_msgs/msg/Twist"](linear=vec(x=float(vx), y=float(vy), z=0.0),
                                             angular=vec(x=0.0, y=0.0, z=float(yaw_rate)))
        zeros = np.zeros(36, np.float64)
        msg = t[ODOM_TYPE](
            header=self.header(stamp_ns, "odom"), child_frame_id="base_link",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=zeros),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=zeros))
        self.write_message(config.TOPIC_ODOM, ODOM_TYPE, stamp_ns, msg)

    # --- finishing ---
    def close(self) -> Path:
        """Finish the bag and move it to its final path; return that path."""
        if not getattr(self, "_tmp", None):
            return self.path
        try:
            self._writer.close()
            if self.path.exists():
                raise BagError(f"{self.path}: appeared while writing; not overwriting it")
            os.replace(self._tmp, self.path)
        except BagError:
            self.abort()
            raise
        except Exception as exc:
            self.abort()
            raise BagError(f"{self.path}: cannot finish the bag: {_why(exc)}") from None
        shutil.rmtree(self._tmpdir, ignore_errors=True)
        self._tmp = None
        return self.path

    def abort(self) -> None:
        """Drop everything written so far (nothing appears under the final path)."""
        if getattr(self, "_tmp", None) is None:
            return
        try:
            self._writer.abort()
        except Exception:  # noqa: BLE001 - the temporary folder is removed anyway
            pass
        shutil.rmtree(self._tmpdir, ignore_errors=True)
        self._tmp = None

    def __enter__(self) -> "DriveLogWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

"""Reading rosbags (ROS1 .bag, ROS2 sqlite3 / mcap): images paired with steering, and bag info.

Pairing: the rule of :mod:`lib.data.log`. One streaming pass over the bag (:func:`_read`):
choose the topics, scan the messages (raw images copied as they arrive, compressed ones kept
encoded), check the message counts, pair, then put the frames in (camera, stamp) order and
decode the compressed ones on a thread pool.

Every failure of rosbags, sqlite, mcap or the codecs on a bad file is re-raised as a
:class:`~lib.errors.BagError` naming the file; nothing else escapes the readers. Image checks
are :mod:`lib.data.images`'s; only regular files are opened (no FIFO, no device). The
metadata's message counts size the raw-frame buffer only up to what the storage files can
hold (an inflated ``message_count`` is then refused by the count check, not by a petabyte
allocation). Real CSV +
JPEG folders are not bags: :func:`lib.data.sources.open_log` routes them to
:mod:`lib.data.real`.
"""
from __future__ import annotations

import os
import stat
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from lib.data.images import decode_compressed, decode_message, file_kind, message_info
from lib.data.log import (IMAGE_TYPES, STEERING_TYPE, DriveLog, camera_of_topic, label_problem,
                          log_format, pair_latest, parallel_map, progress_bar, typestore, why)
from lib.errors import BagError

ALL_TOPICS = "*"
"""``image_topic`` value meaning every image topic of the bag (used by :func:`bag_info`)."""


def rosbag_format(path: Path) -> str:
    """``"ros1"``, ``"sqlite3"`` or ``"mcap"``; BagError for anything else (a real folder too)."""
    fmt = log_format(path)
    if fmt == "real":
        raise BagError(f"{path}: a real CSV + JPEG folder, not a bag (open it with "
                       "lib.data.open_log or read_real_folder)")
    return fmt


class _Reader:
    """AnyReader whose every failure is a BagError naming the bag."""

    def __init__(self, path: Path, fmt: str):
        # lazy: rosbags is heavy and only bag reading needs it
        from rosbags.highlevel import AnyReader

        self.path, self.fmt = path, fmt
        self.where = str(path)
        files = [path]
        if path.is_dir():  # name the storage files too: rosbags' messages often do not
            files = sorted(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
            self.where += f" ({', '.join(p.name for p in files) or 'no storage file'})"
            files.append(path / "metadata.yaml")
        self.storage_bytes = 0  # what the storage holds: a bound on what its messages can hold
        for f in files:  # rosbags would block on a FIFO and read a device without end
            try:
                st = os.stat(f)
            except OSError as exc:
                raise BagError(f"{f}: cannot open {fmt} bag: {why(exc)}") from None
            if not stat.S_ISREG(st.st_mode):
                raise BagError(f"{f}: {file_kind(st.st_mode)}, not a regular file of a {fmt} "
                               "bag; refused")
            self.storage_bytes += st.st_size
        try:
            self.reader = AnyReader([path], default_typestore=typestore(False))
            self.reader.open()
            self.topics = self.reader.topics
            self.duration_ns = self.reader.duration if self.reader.message_count else 0
        except Exception as exc:  # rosbags, sqlite, mcap, yaml, struct, UnicodeDecodeError...
            raise BagError(f"{self.where}: cannot open {fmt} bag: {why(exc)}") from None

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
                raise BagError(f"{self.where}: cannot read messages: {why(exc)}") from None
            yield conn.topic, conn.msgtype, t, msg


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


def _stamp(msg) -> int:
    """Header stamp of a message, ns."""
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _mixed(path: Path, first: dict, topic: str, stamp: int, hw) -> None:
    """Raise the mixed-sizes BagError."""
    h0, w0 = first["shape"][:2]
    raise BagError(f"{path}: images of mixed sizes in one log: {first['topic']} is {w0}x{h0}, "
                   f"{topic} at stamp {stamp} ns is {hw[1]}x{hw[0]}")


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


def _skew_ns(path: Path, max_skew_s) -> int:
    """``max_skew_s`` in ns; BagError unless a finite number >= 0."""
    try:
        skew_ns = int(round(float(max_skew_s) * 1e9))
    except (TypeError, ValueError, OverflowError):
        skew_ns = -1
    if skew_ns < 0:
        raise BagError(f"{path}: max_skew_s={max_skew_s!r}: expected a finite number >= 0")
    return skew_ns


class _Scan:
    """The streaming part of a read: every message checked and stored as it arrives."""

    def __init__(self, path: Path, topics: dict, names: list, keep: bool, storage_bytes: int):
        self.path, self.topics, self.names, self.keep = path, topics, names, keep
        self.storage_bytes = storage_bytes
        self.which = {name: i for i, name in enumerate(names)}
        self.capacity = sum(max(topics[n].msgcount, 0) for n in names)
        self.a_topic, self.a_stamp, self.s_stamp, self.s_angle, self.s_speed = [], [], [], [], []
        self.encoded: dict[int, object] = {}   # arrival index -> compressed message
        self.first: dict = {}                  # shape and topic of the first image
        self.buf = None
        self.counts: Counter = Counter()

    def add(self, topic: str, msgtype: str, msg) -> None:
        """Store one message of an image or the steering topic."""
        self.counts[topic] += 1
        if topic not in self.which:
            self._steering(topic, msg)
        else:
            self._image(topic, msgtype, msg)

    def _steering(self, topic: str, msg) -> None:
        try:
            self.s_stamp.append(_stamp(msg))
            self.s_angle.append(float(msg.drive.steering_angle))
            self.s_speed.append(float(msg.drive.speed))
        except AttributeError as exc:
            raise BagError(f"{self.path}: {topic}: not an {STEERING_TYPE}: {why(exc)}") from None
        problem = label_problem(self.s_angle[-1], self.s_speed[-1])
        if problem:
            k = len(self.s_stamp) - 1
            raise BagError(f"{self.path}: {topic}: steering command {k} (stamp "
                           f"{self.s_stamp[-1]} ns): {problem}")

    def _image(self, topic: str, msgtype: str, msg) -> None:
        path, first = self.path, self.first
        h, w, kind = message_info(msg, msgtype, path, topic)
        i = len(self.a_stamp)
        if i >= self.capacity:
            raise BagError(f"{path}: topic {topic}: more messages than the bag's metadata "
                           f"counts ({self.topics[topic].msgcount})")
        try:
            self.a_stamp.append(_stamp(msg))
        except AttributeError as exc:
            raise BagError(f"{path}: {topic}: message without a header: {why(exc)}") from None
        self.a_topic.append(self.which[topic])
        if kind == "compressed":
            self.encoded[i] = msg
            if first:
                return
            img = decode_compressed(msg, path, topic, self.a_stamp[-1])
            h, w = img.shape[:2]
        if not first:
            first.update(shape=(h, w, 3), topic=topic)
        elif (h, w, 3) != first["shape"]:
            _mixed(path, first, topic, self.a_stamp[-1], (h, w))
        if kind != "compressed":
            if self.buf is None or (self.keep and i >= len(self.buf)):
                self._grow(i, len(msg.data), (h, w, 3))
            self.buf[i if self.keep else 0] = decode_message(msg, kind)

    def _grow(self, i: int, msg_bytes: int, shape: tuple) -> None:
        """Room for raw frame ``i``: at most what the metadata counts and the storage can hold.

        The metadata's counts are not trusted beyond the storage's size (an inflated
        ``message_count`` would otherwise allocate petabytes); when the storage is compressed
        and holds more frames than its size suggests, the buffer doubles.
        """
        if not self.keep:
            self.buf = np.empty((1, *shape), np.uint8)
            return
        fits = self.storage_bytes // max(msg_bytes, 1) + 1
        n = min(self.capacity, max(fits, 2 * i, 16))
        old, self.buf = self.buf, np.empty((n, *shape), np.uint8)
        if old is not None:
            self.buf[:i] = old[:i]

    def check_counts(self, expected_topics: list) -> None:
        """BagError when a topic read fewer or more messages than the metadata counts."""
        for name in expected_topics:  # rosbags reads 0 messages silently on a QoS mismatch
            expected, got = self.topics[name].msgcount, self.counts[name]
            if expected <= 0 and got == 0:
                raise BagError(f"{self.path}: topic {name} has no messages")
            if got != expected:
                raise BagError(f"{self.path}: topic {name}: the bag's metadata counts {expected} "
                               f"messages but {got} could be read (QoS profiles or types in "
                               "metadata.yaml that differ from the storage file?)")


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


def _scan(path: Path, fmt: str, image_topic, steering_topic, keep: bool,
          progress: bool) -> tuple[_Scan, str, int]:
    """Open the bag, choose the topics and scan their messages: (scan, steering topic, duration)."""
    reader, bar = _Reader(path, fmt), None
    try:
        topics = reader.topics
        names = _choose(path, topics, image_topic, IMAGE_TYPES, "image", "image_topic")
        steer = _choose(path, topics, steering_topic, (STEERING_TYPE,), "steering",
                        "steering_topic")
        if len(steer) != 1:
            raise BagError(f"{path}: pass one steering topic, not {len(steer)}")
        scan = _Scan(path, topics, names, keep, reader.storage_bytes)
        bar = progress_bar(progress, total=scan.capacity + topics[steer[0]].msgcount,
                           desc=f"read {path.name}")
        for topic, msgtype, _t, msg in reader.messages(names + steer):
            scan.add(topic, msgtype, msg)
            bar.update()
    finally:
        reader.close()
        if bar is not None:
            bar.close()
    scan.check_counts(names + steer)
    return scan, steer[0], reader.duration_ns


def _pair(path: Path, scan: _Scan, steer_topic: str, skew_ns: int, max_skew_s):
    """(angles, image topic indices, image stamps, rows, cmd) of a scan; BagError if none pairs."""
    angle = np.asarray(scan.s_angle, np.float64)  # finite and in range: checked by the scan
    img_topic, img_stamp = np.asarray(scan.a_topic, np.int64), np.asarray(scan.a_stamp, np.int64)
    steer_stamp = np.asarray(scan.s_stamp, np.int64)
    cmd = pair_latest(img_stamp, steer_stamp, skew_ns)
    kept = np.flatnonzero(cmd >= 0)
    if kept.size == 0:
        def span(a):
            return f"[{a.min() / 1e9:.3f}, {a.max() / 1e9:.3f}] s" if a.size else "none"
        raise BagError(f"{path}: no image could be paired with a steering command at or before "
                       f"it within {max_skew_s} s: image stamps {span(img_stamp)}, steering "
                       f"stamps {span(steer_stamp)}")
    cams = np.array([camera_of_topic(t) for t in scan.names])[img_topic[kept]]
    rows = kept[np.lexsort((img_stamp[kept], cams))]
    return angle, img_topic, img_stamp, rows, cmd


def _place(scan: _Scan, rows: np.ndarray) -> tuple[np.ndarray, list]:
    """(images, decode targets): raw frames reordered into (camera, stamp) order, in place."""
    buf, encoded, shape = scan.buf, scan.encoded, scan.first["shape"]
    if not scan.keep:
        images = buf if buf is not None else np.empty((1, *shape), np.uint8)
        return images, [(0, r) for r in rows if r in encoded]
    if buf is None:
        return np.empty((len(rows), *shape), np.uint8), list(enumerate(rows))
    _permute_in_place(buf, rows)
    images = buf[: len(rows)]
    if len(rows) < len(buf) // 2:  # do not keep a mostly unused buffer alive
        images = images.copy()
    return images, [(j, r) for j, r in enumerate(rows) if r in encoded]


def _read(path: Path, fmt: str, image_topic, steering_topic, max_skew_s: float,
          keep: bool = True, threads: int | None = None, progress: bool = False) -> _Read:
    """Read, check, pair and decode a bag in one streaming pass.

    Raw images are copied as they arrive into one buffer (in arrival order, sized from the
    bag's message counts) and reordered in place afterwards; compressed ones are kept encoded
    and decoded on a thread pool into their final slots. ``keep=False`` checks every image but
    keeps none (for :func:`bag_info`).
    """
    skew_ns = _skew_ns(path, max_skew_s)
    scan, steer_topic, duration_ns = _scan(path, fmt, image_topic, steering_topic, keep, progress)
    angle, img_topic, img_stamp, rows, cmd = _pair(path, scan, steer_topic, skew_ns, max_skew_s)
    images, targets = _place(scan, rows)
    names, first = scan.names, scan.first

    def decode(target) -> None:
        j, r = target
        img = decode_compressed(scan.encoded[r], path, names[img_topic[r]], img_stamp[r])
        if img.shape != first["shape"]:
            _mixed(path, first, names[img_topic[r]], img_stamp[r], img.shape[:2])
        images[j] = img

    parallel_map(decode, targets, threads, desc=f"decode {path.name}", progress=progress)
    return _Read(fmt, scan.topics, duration_ns, names, steer_topic, img_topic, img_stamp, angle,
                 np.asarray(scan.s_speed, np.float64), rows, cmd[rows], images)


def read_drive_log(path, image_topic=None, steering_topic=None, max_skew_s: float = 0.1, *,
                   threads: int | None = None, progress: bool = False) -> DriveLog:
    """Images paired with steering from a rosbag (ROS1 .bag, ROS2 sqlite3 / mcap folder).

    image_topic: None (the one image topic), a name, or a list (e.g. both ZED lenses); a raw
    name also finds its ``/compressed`` twin. steering_topic: None (the one
    AckermannDriveStamped topic) or a name. Pairing: see :mod:`lib.data.log`. Images are a
    fresh writable array (never rosbags' read-only buffers). Real folders: use
    :func:`lib.data.sources.open_log`.
    """
    path = Path(path)
    fmt = rosbag_format(path)
    r = _read(path, fmt, image_topic, steering_topic, max_skew_s, True, threads, progress)
    return DriveLog(images=r.images, steering=r.steer_angle[r.cmd].astype(np.float32),
                    stamps_ns=r.img_stamp[r.rows], camera=r.cameras()[r.rows], source=path,
                    image_topics=tuple(r.image_topics), steering_topic=r.steering_topic,
                    n_unpaired=len(r.img_stamp) - len(r.rows),
                    run=path.stem if fmt == "ros1" else path.name,
                    speed=r.steer_speed[r.cmd].astype(np.float32))


def bag_info(path, image_topic=None, steering_topic=None, max_skew_s: float = 0.1) -> dict:
    """A JSON-able description of a rosbag: format, topics, types, counts, duration, pairing.

    image_topic None means every image topic. Every image is decoded once to check it (and then
    dropped), so the same bad input fails here as in :func:`read_drive_log`.
    """
    path = Path(path)
    fmt = rosbag_format(path)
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

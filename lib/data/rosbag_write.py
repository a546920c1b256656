"""Writing drive logs as rosbags (ROS1 .bag, ROS2 sqlite3 / mcap): :class:`DriveLogWriter`.

Topics and types are those of docs/REFERENCE.md (topics); message types and formats are
:mod:`lib.data.log`'s. A bag is written under a temporary name next to its final path and
appears at that path only when the writer closes cleanly.

Partials and signals: the temporary folder is ``.<name>.<host>-<pid>.<random>.partial``
next to the final path. An exception removes it; so does SIGTERM, handled like SIGINT: while
at least one writer is open in the main thread, a SIGTERM handler installed by the writers
removes every open writer's partial, then calls the handler that was there before (or, when
that was the default, raises KeyboardInterrupt, so the command line ends with "interrupted");
the previous handler is restored when the last writer closes. A SIGKILL cannot be handled:
its partial stays until the next writer in the same folder sweeps every partial of this host
whose pid is no longer alive (:func:`sweep_partials`).
"""
from __future__ import annotations

import math
import os
import re
import shutil
import signal
import tempfile
import threading
from collections import Counter
from pathlib import Path

import cv2
import numpy as np

from lib import config
from lib.data.log import (COMPRESSED_TYPE, FORMATS, IMAGE_TYPE, JPEG_QUALITY, ODOM_TYPE,
                          RAW_ENCODINGS, STEERING_TYPE, typestore, why)
from lib.errors import BagError

_PARTIAL = re.compile(r"^\..+\.([A-Za-z0-9]*)-(\d+)\.[A-Za-z0-9_]+\.partial$")
"""Name of a writer's temporary folder: ``.<name>.<host>-<pid>.<random>.partial``."""
_ACTIVE: set = set()
"""Open writers whose partial the SIGTERM handler removes."""
_SIGNAL = {"previous": None, "installed": False}


def _host() -> str:
    """This machine's name, letters and digits only (a pid means something on its host only)."""
    return re.sub(r"[^A-Za-z0-9]", "", os.uname().nodename if hasattr(os, "uname") else "")[:32]


def _alive(pid: int) -> bool:
    """True unless no process ``pid`` exists (another user's process counts as alive)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OverflowError, ValueError):
        return False  # not a pid at all
    except OSError:
        return True
    return True


def sweep_partials(folder) -> list:
    """Remove the partials of this host's writers that died (SIGKILL, power loss) in ``folder``.

    Returns the folders removed. Partials of live processes and of other hosts are left alone.
    """
    removed = []
    try:
        entries = list(Path(folder).iterdir())
    except OSError:
        return removed
    for p in entries:
        m = _PARTIAL.match(p.name)
        if (m and m.group(1) == _host() and p.is_dir() and not p.is_symlink()
                and not _alive(int(m.group(2)))):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def _on_sigterm(signum, frame) -> None:
    """Remove every open writer's partial, then do what SIGTERM did before (see the module)."""
    previous = _SIGNAL["previous"]
    for w in list(_ACTIVE):
        w.abort()
    if callable(previous):
        previous(signum, frame)
    raise KeyboardInterrupt(f"signal {signum}")


def _register(writer) -> None:
    """Add an open writer; the first one installs the SIGTERM handler (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        _ACTIVE.add(writer)  # signal handlers can only be set in the main thread
        return
    if not _SIGNAL["installed"]:
        previous = signal.getsignal(signal.SIGTERM)
        if previous != signal.SIG_IGN:
            _SIGNAL.update(previous=previous, installed=True)
            signal.signal(signal.SIGTERM, _on_sigterm)
    _ACTIVE.add(writer)


def _unregister(writer) -> None:
    """Drop a closed writer; the last one restores the previous SIGTERM handler."""
    _ACTIVE.discard(writer)
    if (not _ACTIVE and _SIGNAL["installed"]
            and threading.current_thread() is threading.main_thread()):
        previous = _SIGNAL["previous"]
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)
        _SIGNAL.update(previous=None, installed=False)


class DriveLogWriter:
    """Record a drive log (images, steering, odometry) as a ROS1 or ROS2 bag, atomically.

    Topics and types are those of docs/REFERENCE.md (topics). The bag is written inside a
    temporary folder next to ``path`` and moved to ``path`` when the writer closes cleanly; on
    an exception or a SIGTERM it is removed (see the module docstring). An existing ``path`` is
    never overwritten.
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
        self._tmp, self._writer = None, None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            sweep_partials(path.parent)
            _register(self)   # before the partial exists: a SIGTERM from here on removes it
            self._tmpdir = Path(tempfile.mkdtemp(prefix=f".{path.name}.{_host()}-{os.getpid()}.",
                                                 suffix=".partial", dir=path.parent))
        except OSError as exc:
            _unregister(self)
            raise BagError(f"{path}: cannot create a bag here: {why(exc)}") from None
        except BaseException:
            _unregister(self)
            raise
        tmp = self._tmp = self._tmpdir / path.name
        try:
            # lazy: rosbags is heavy and only bag writing needs it
            if fmt == "ros1":
                from rosbags.rosbag1 import Writer as Writer1

                self._writer = Writer1(tmp)
            else:
                from rosbags.rosbag2 import StoragePlugin, Writer as Writer2

                plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
                self._writer = Writer2(tmp, version=Writer2.VERSION_LATEST, storage_plugin=plugin)
            self._writer.open()
        except BaseException as exc:   # an interrupt while opening too: no partial is left
            self.abort()
            if isinstance(exc, Exception):
                raise BagError(f"{path}: cannot create {fmt} bag: {why(exc)}") from None
            raise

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
                           f"{why(exc)}") from None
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
            raise BagError(f"{self.path}: cannot finish the bag: {why(exc)}") from None
        shutil.rmtree(self._tmpdir, ignore_errors=True)
        self._tmp = None
        _unregister(self)
        return self.path

    def abort(self) -> None:
        """Drop everything written so far (nothing appears under the final path)."""
        if getattr(self, "_tmp", None) is None:
            return
        _unregister(self)
        try:
            if self._writer is not None:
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

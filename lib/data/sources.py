"""Drive logs from paths: the ONE place that routes a path to its reader.

:func:`open_log` (one bag or real folder -> a DriveLog), :func:`log_info` (its description),
:func:`load_logs` (many). A path is classified by :func:`lib.data.log.log_format`; bags go to
:mod:`lib.data.rosbag_read`, the authors' CSV + JPEG folders to :mod:`lib.data.real`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from lib import config
from lib.data.dataset import FrameSet
from lib.data.log import CAMERAS, DriveLog, camera_of_topic, log_format
from lib.data.real import read_real_folder, real_info
from lib.data.rosbag_read import bag_info, read_drive_log
from lib.errors import BagError, DataError

__all__ = ["CAMERAS", "load_logs", "log_info", "open_log"]


def _real_camera(path: Path, image_topic, camera: str) -> str:
    """The lens of a real folder asked by ``camera`` or, when given, ``image_topic``."""
    if image_topic is None:
        return camera
    asked = [image_topic] if isinstance(image_topic, str) else list(image_topic)
    cams = {t if t in CAMERAS else camera_of_topic(t) for t in asked}  # a lens topic: its camera
    cam = cams.pop() if len(cams) == 1 else "both"
    if camera != "both" and cam != camera:
        raise BagError(f"{path}: image_topic {image_topic!r} is not of camera {camera!r}")
    return cam


def open_log(path, image_topic=None, steering_topic=None, camera: str = "both",
             max_skew_s: float = 0.1, max_frames: int = 0, progress: bool = False, *,
             threads: int | None = None) -> DriveLog:
    """The DriveLog of one bag or real folder, with the lenses ``camera`` asks for.

    Bags: ``image_topic`` None reads, for "left" / "right", that ZED topic; for "both", both
    ZED topics, or the bag's one image topic when it has not the ZED names (e.g. the authors'
    ``rgb_raw`` topic). A given ``image_topic`` (a name or a list; a raw name also finds its
    ``/compressed`` twin) is read as is, then ``camera`` keeps its lens. ``steering_topic``
    None: the one AckermannDriveStamped topic. Pairing within ``max_skew_s``: see
    :mod:`lib.data.log`.

    Real folders: labels are the CSV's (``steering_topic`` and ``max_skew_s`` do not apply);
    ``image_topic`` may name the lens ("left" | "right" | "both" or a ZED lens topic); at most
    ``max_frames`` frames per camera (0 = all; bags are always read whole).
    """
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such bag or folder")
    if camera not in CAMERAS:
        raise DataError(f"{path}: camera={camera!r}, choose one of {', '.join(CAMERAS)}")
    if isinstance(max_frames, bool) or not isinstance(max_frames, (int, np.integer)) \
            or max_frames < 0:
        raise DataError(f"{path}: max_frames={max_frames!r}: expected an integer >= 0 "
                        "(0 = all frames)")
    if log_format(path) == "real":
        return read_real_folder(path, camera=_real_camera(path, image_topic, camera),
                                max_frames=max_frames, threads=threads, progress=progress)
    kwargs = dict(steering_topic=steering_topic, max_skew_s=max_skew_s, threads=threads,
                  progress=progress)
    if image_topic is not None:
        log = read_drive_log(path, image_topic, **kwargs)
        if camera != "both":
            log = log.select(log.camera == camera)
            if not len(log):
                raise BagError(f"{path}: image_topic {image_topic!r} has no frame of camera "
                               f"{camera!r}")
        return log
    if camera != "both":
        return read_drive_log(path, config.TOPIC_LEFT if camera == "left" else config.TOPIC_RIGHT,
                              **kwargs)
    try:
        return read_drive_log(path, [config.TOPIC_LEFT, config.TOPIC_RIGHT], **kwargs)
    except BagError:
        return read_drive_log(path, **kwargs)


def log_info(path, image_topic=None, steering_topic=None, max_skew_s: float = 0.1) -> dict:
    """A JSON-able description of one bag or real folder (every image is decoded once).

    Bags: format, topics, types, counts, duration, paired / unpaired images (``image_topic``
    None: every image topic). Real folders: CSV, cameras, gaps, renamed files, label range.
    """
    path = Path(path)
    if log_format(path) == "real":
        return real_info(path)
    return bag_info(path, image_topic, steering_topic, max_skew_s)


def load_logs(data, camera: str = "both", progress: bool = False, max_frames: int = 0, *,
              image_topic=None, steering_topic=None, max_skew_s: float = 0.1):
    """``data`` (a path, a DriveLog, a list of them, or a FrameSet): a list of DriveLogs, or the
    FrameSet.

    Paths are read by :func:`open_log` with the other arguments (``image_topic``,
    ``steering_topic``, ``max_skew_s``: for bags; ``max_frames``: for real folders).
    """
    if isinstance(data, FrameSet):
        return data
    items = data if isinstance(data, (list, tuple)) else [data]
    if not items:
        raise DataError("no drive logs given")
    return [open_log(x, image_topic, steering_topic, camera, max_skew_s, max_frames, progress)
            if isinstance(x, (str, Path)) else x for x in items]

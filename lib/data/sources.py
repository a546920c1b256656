"""Drive logs from paths: one bag or real folder (:func:`read_logs`), or many (:func:`load_logs`)."""
from __future__ import annotations

from pathlib import Path

from lib import config
from lib.data.bags import bag_format, read_drive_log
from lib.data.dataset import FrameSet
from lib.data.real import read_real_folder
from lib.errors import BagError, DataError

CAMERAS = ("both", "left", "right")
"""Lens choices of the data commands."""


def read_logs(path, camera: str = "both", progress: bool = False, max_frames: int = 0):
    """The DriveLog of one bag or real folder, with the lenses ``camera`` asks for.

    Bags: "left" / "right" read that ZED topic; "both" reads both ZED topics, or the bag's one
    image topic when it has not the ZED names (e.g. the authors' ``rgb_raw`` topic). Real
    folders: at most ``max_frames`` frames per camera (0 = all).
    """
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such bag or folder")
    if camera not in CAMERAS:
        raise DataError(f"{path}: camera={camera!r}, choose one of {', '.join(CAMERAS)}")
    if bag_format(path) == "real":
        return read_real_folder(path, camera=camera, max_frames=max_frames, progress=progress)
    if camera != "both":
        return read_drive_log(path, config.TOPIC_LEFT if camera == "left" else config.TOPIC_RIGHT,
                              progress=progress)
    try:
        return read_drive_log(path, [config.TOPIC_LEFT, config.TOPIC_RIGHT], progress=progress)
    except BagError:
        return read_drive_log(path, progress=progress)


def load_logs(data, camera: str = "both", progress: bool = False, max_frames: int = 0):
    """``data`` (a path, a DriveLog, a list of them, or a FrameSet) as a list of DriveLogs, or the FrameSet."""
    if isinstance(data, FrameSet):
        return data
    items = data if isinstance(data, (list, tuple)) else [data]
    if not items:
        raise DataError("no drive logs given")
    return [read_logs(x, camera, progress, max_frames) if isinstance(x, (str, Path)) else x
            for x in items]

"""Drive logs: bags (ROS1 / ROS2 sqlite3 / mcap), the authors' real folders, training datasets.

Layers: :mod:`~lib.data.log` (the DriveLog type, pairing, formats) <- :mod:`~lib.data.rosbag_read`,
:mod:`~lib.data.rosbag_write`, :mod:`~lib.data.real`, :mod:`~lib.data.dataset` <-
:mod:`~lib.data.sources` (:func:`open_log` / :func:`log_info`: the one place that routes a path).
"""
from lib.data.log import CAMERAS, FORMATS, DriveLog, log_format, pair_latest
from lib.data.real import import_real, read_real_folder
from lib.data.rosbag_read import bag_info, read_drive_log
from lib.data.rosbag_write import DriveLogWriter
from lib.data.sources import load_logs, log_info, open_log

__all__ = ["CAMERAS", "FORMATS", "DriveLog", "DriveLogWriter", "bag_info", "import_real",
           "load_logs", "log_format", "log_info", "open_log", "pair_latest", "read_drive_log",
           "read_real_folder"]

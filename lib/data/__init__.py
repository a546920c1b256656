"""Drive logs: bags (ROS1 / ROS2 sqlite3 / mcap), the authors' real folders, training datasets."""
from lib.data.bags import DriveLog, DriveLogWriter, bag_info, pair_latest, read_drive_log
from lib.data.real import import_real, read_real_folder

__all__ = ["DriveLog", "DriveLogWriter", "bag_info", "import_real", "pair_latest",
           "read_drive_log", "read_real_folder"]

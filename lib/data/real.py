"""The authors' real folders (one header-less CSV ``image_file,steering_rad,speed_m_s`` + JPEGs).

File names are capture wall-clock times ``MM_DD_HH_MM_SS_mmm[_left|_right][_resized].jpg``; the
year is not recorded, so every stamp is taken in :data:`REAL_YEAR`, UTC. A name without a lens
suffix is the left lens. Quirks handled (see racecar-real/README.md): CSV names whose file exists
only with a ``_resized`` suffix (found and counted in ``DriveLog.n_renamed``); labels beyond
+-0.34 rad (kept raw here, saturated by the dataset); uneven frame rate (the dataset breaks
sequences at gaps).

Refused, in one line naming the CSV line and file: labels that are not finite or beyond
:data:`~lib.data.log.MAX_ABS_STEERING` / :data:`~lib.data.log.MAX_ABS_SPEED`, two rows of one
image (same camera and stamp), images that are not regular files or are not complete JPEG /
PNG data of the kind their suffix says (rules of :mod:`lib.data.images`), mixed image sizes.
"""
from __future__ import annotations

import csv
import io
import os
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from lib import config
from lib.data.images import MAX_TEXT_BYTES, read_image_file, read_regular_file
from lib.data.log import CAMERAS, DriveLog, label_problem, parallel_map
from lib.data.rosbag_write import DriveLogWriter
from lib.errors import BagError

REAL_YEAR = 2024
"""Year given to the real stamps (the file names carry none); a leap year, so 02_29 parses."""
_NAME = re.compile(r"(\d{2})_(\d{2})_(\d{2})_(\d{2})_(\d{2})_(\d{3})(?:_(left|right))?"
                   r"(?:_resized)?\.(?:jpe?g|png)", re.IGNORECASE)


@dataclass
class RealRows:
    """The rows of a real folder's CSV, checked, in (camera, stamp) order; images not read."""

    folder: Path
    csv: Path
    files: list            # N image paths
    steering: np.ndarray   # (N,) float32 rad, raw
    speed: np.ndarray      # (N,) float32 m/s
    stamps_ns: np.ndarray  # (N,) int64
    camera: np.ndarray     # (N,) str
    n_renamed: int         # CSV names found only under their _resized name
    lines: np.ndarray      # (N,) int64 CSV line of each image

    def where(self, i: int) -> str:
        """``CSV:line: image file`` of frame ``i``, for error messages."""
        return f"{self.csv}:{self.lines[i]}: {self.files[i]}"


def stamp_from_name(name: str) -> tuple[int, str]:
    """(stamp ns, camera) from ``MM_DD_HH_MM_SS_mmm[_left|_right]...jpg``; ValueError if not."""
    m = _NAME.fullmatch(name)
    if not m:
        raise ValueError(f"file name {name!r} is not MM_DD_HH_MM_SS_mmm[_left|_right].jpg")
    mo, d, h, mi, s, ms = (int(g) for g in m.groups()[:6])
    t = datetime(REAL_YEAR, mo, d, h, mi, s, tzinfo=timezone.utc)
    ns = int(t.timestamp()) * 1_000_000_000 + ms * 1_000_000
    return ns, (m.group(7) or "left").lower()


def _find_csv(folder: Path) -> Path:
    if not folder.is_dir():
        raise BagError(f"{folder}: not a folder")
    found = sorted(folder.glob("*.csv"))
    if not found:
        raise BagError(f"{folder}: no CSV (image_file,steering_rad,speed) in this folder")
    if len(found) > 1:
        raise BagError(f"{folder}: {len(found)} CSV files, expected one: "
                       f"{', '.join(p.name for p in found)}")
    return found[0]


def scan_real_folder(folder, camera: str = "both", max_frames: int = 0) -> RealRows:
    """Parse and check a real folder's CSV; ``max_frames`` > 0 keeps the first frames per camera."""
    folder = Path(folder)
    if camera not in CAMERAS:
        raise BagError(f"{folder}: camera {camera!r}: choose one of {', '.join(CAMERAS)}")
    if isinstance(max_frames, bool) or not isinstance(max_frames, (int, np.integer)) \
            or max_frames < 0:
        raise BagError(f"{folder}: max_frames={max_frames!r}: expected an integer >= 0 "
                       "(0 = all frames)")
    path = _find_csv(folder)
    on_disk = set(os.listdir(folder))
    files, steer, speed, stamps, cams, line_nos = [], [], [], [], [], []
    seen: dict = {}  # (camera, stamp) -> CSV line
    renamed = 0
    try:
        text = read_regular_file(path, MAX_TEXT_BYTES, "CSV").decode("utf-8")
        lines = list(csv.reader(io.StringIO(text, newline="")))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise BagError(f"{path}: cannot read the CSV: {type(exc).__name__}: {exc}") from None
    for no, row in enumerate(lines, 1):
        if not row or not "".join(row).strip():
            continue
        where = f"{path}:{no}"
        if len(row) != 3:
            raise BagError(f"{where}: {len(row)} fields, expected image_file,steering_rad,speed")
        name = row[0].strip()
        try:
            angle, spd = float(row[1]), float(row[2])
        except ValueError:
            raise BagError(f"{where}: steering {row[1]!r} / speed {row[2]!r}: "
                           "not a number") from None
        problem = label_problem(angle, spd)
        if problem:
            raise BagError(f"{where}: {problem} (steering {row[1].strip()!r}, speed "
                           f"{row[2].strip()!r})")
        try:
            ns, cam = stamp_from_name(name)
        except ValueError as exc:
            raise BagError(f"{where}: {exc}") from None
        if (cam, ns) in seen:
            raise BagError(f"{where}: {name} is the {cam} frame of the same instant as line "
                           f"{seen[cam, ns]} (a duplicate row)")
        seen[cam, ns] = no
        if name not in on_disk:
            stem, dot, ext = name.rpartition(".")
            alt = f"{stem}_resized.{ext}"
            if alt not in on_disk:
                raise BagError(f"{where}: names {name}, which is not in the folder "
                               f"(nor {alt})")
            name, renamed = alt, renamed + 1
        if camera in ("both", cam):
            files.append(folder / name), steer.append(angle), speed.append(spd)
            stamps.append(ns), cams.append(cam), line_nos.append(no)
    if not files:
        raise BagError(f"{path}: no frames of camera {camera!r} listed")
    stamps_a, cams_a = np.asarray(stamps, np.int64), np.asarray(cams)
    order = np.lexsort((stamps_a, cams_a))
    if max_frames > 0:
        rank = np.zeros(len(order), np.int64)  # position of each ordered frame within its camera
        for cam in np.unique(cams_a):
            sel = cams_a[order] == cam
            rank[sel] = np.arange(sel.sum())
        order = order[rank < max_frames]
    return RealRows(folder, path, [files[i] for i in order],
                    np.asarray(steer, np.float32)[order], np.asarray(speed, np.float32)[order],
                    stamps_a[order], cams_a[order], renamed,
                    np.asarray(line_nos, np.int64)[order])


def _read_image(rows: RealRows, i: int, first: np.ndarray | None = None
                ) -> tuple[np.ndarray, bytes]:
    """(BGR image, file bytes) of frame ``i``; BagError naming the CSV line and the file when it
    is not a complete image of its suffix's kind, or not of ``first``'s size."""
    try:
        img, data, problem = read_image_file(rows.files[i])
    except BagError as exc:
        raise BagError(f"{rows.csv}:{rows.lines[i]}: {exc}") from None
    if img is None:
        raise BagError(f"{rows.where(i)}: {problem}")
    if first is not None and img.shape != first.shape:
        raise BagError(f"{rows.where(i)}: image of mixed size {img.shape[1]}x{img.shape[0]}"
                       f" in one log ({rows.files[0].name} is "
                       f"{first.shape[1]}x{first.shape[0]})")
    return img, data


def _load_images(rows: RealRows, threads: int | None, progress: bool) -> np.ndarray:
    """(N, H, W, 3) uint8 BGR images of ``rows``; BagError on mixed sizes."""
    first = _read_image(rows, 0)[0]
    out = np.empty((len(rows.files), *first.shape), np.uint8)

    def load(i: int) -> None:
        out[i] = first if i == 0 else _read_image(rows, i, first)[0]

    parallel_map(load, range(len(rows.files)), threads, desc=f"read {rows.folder.name}",
                 progress=progress)
    return out


def read_real_folder(folder, camera: str = "both", max_frames: int = 0, *,
                     threads: int | None = None, progress: bool = False) -> DriveLog:
    """A real folder as a DriveLog, frames sorted by (camera, stamp), labels raw (not saturated)."""
    rows = scan_real_folder(folder, camera, max_frames)
    return DriveLog(images=_load_images(rows, threads, progress), steering=rows.steering,
                    stamps_ns=rows.stamps_ns, camera=rows.camera, source=rows.folder,
                    image_topics=(), steering_topic=None, n_unpaired=0, run=rows.folder.name,
                    n_renamed=rows.n_renamed, speed=rows.speed)


def real_info(folder) -> dict:
    """A JSON-able description of a real folder (every image is decoded once to check it)."""
    rows = scan_real_folder(folder)
    shape = _load_images(rows, None, False).shape[1:]
    gap_ns = config.SEQ_MAX_GAP * config.DT * 1e9
    cams = {}
    for cam in sorted(set(rows.camera)):
        st = rows.stamps_ns[rows.camera == cam]
        cams[cam] = {"frames": int(st.size), "gaps": int(np.sum(np.diff(st) > gap_ns)),
                     "median_dt_s": float(np.median(np.diff(st)) / 1e9) if st.size > 1 else None}
    beyond = np.abs(rows.steering) > config.STEER_LIMIT
    return {"path": str(rows.folder), "format": "real", "csv": rows.csv.name,
            "duration_s": float(rows.stamps_ns.max() - rows.stamps_ns.min()) / 1e9,
            "image_shape": list(shape), "frames": len(rows.files), "cameras": cams,
            "renamed": rows.n_renamed, "beyond_limit": int(beyond.sum()),
            "steering_range_rad": [float(rows.steering.min()), float(rows.steering.max())],
            "images": len(rows.files), "paired": len(rows.files), "unpaired": 0}


def import_real(folder, out, fmt: str = "sqlite3", camera: str = "both",
                max_frames: int = 0) -> Path:
    """Convert a real folder to a bag, keeping the original JPEG bytes in CompressedImage.

    Each frame gets one steering command stamped like it, so reading the bag back
    gives back the CSV's labels exactly. Where two frames of one instant carry different labels
    (left and right rows of a few instants do), the later one is stamped 1 ns later, frame and
    command alike. Images go to the ZED left / right ``.../compressed`` topics.

    Every image is read (regular files only) and decoded before it is written: one that is not
    a complete JPEG / PNG of its suffix's kind, or not of the first image's size, stops the
    import with a BagError naming its CSV line and file, and ``out`` never appears.
    """
    rows = scan_real_folder(folder, camera, max_frames)
    order = np.lexsort((np.asarray(rows.camera), rows.stamps_ns))  # time order for the bag
    first = _read_image(rows, int(order[0]))[0]
    with DriveLogWriter(out, fmt=fmt, compressed=True) as w:
        last, last_label = -1, None
        for i in order:
            ns, label = int(rows.stamps_ns[i]), float(rows.steering[i])
            if ns < last or (ns == last and label != last_label):
                ns = last + 1
            data = _read_image(rows, int(i), first)[1]
            kind = "png" if rows.files[i].suffix.lower() == ".png" else "jpeg"
            w.write_compressed(str(rows.camera[i]), ns, data, kind)
            w.write_steering(ns, label, float(rows.speed[i]))
            last, last_label = ns, label
    return Path(out)


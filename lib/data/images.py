"""Image bytes in, BGR frames out, checked: files of real folders and image messages of bags.

Rules (each refusal is one BagError line naming the file):

- files are read only when they are regular files (a FIFO, a device such as ``/dev/zero`` or a
  symlink to one is refused before it is opened for reading: no hang, no unbounded read) and at
  most :data:`MAX_IMAGE_BYTES` long;
- compressed bytes must be what they claim: a JPEG starts with FF D8 FF and ends with the FF D9
  end-of-image marker (a truncated JPEG, which OpenCV would decode half grey, is refused), a PNG
  starts with its signature and ends with its IEND chunk; PNG bytes named or labelled "jpeg"
  (or the reverse) are refused;
- raw messages must hold exactly ``height x step`` bytes (more data than the image is not
  silently cropped; row padding within ``step`` is allowed, as in ROS).
"""
from __future__ import annotations

import os
import stat
from pathlib import Path

import cv2
import numpy as np

from lib.data.log import COMPRESSED_FORMATS, COMPRESSED_TYPE, RAW_ENCODINGS, why
from lib.errors import BagError

MAX_IMAGE_BYTES = 64 * 2**20
"""Largest image file read, bytes (a 640x360 JPEG is about 50 kB, a 4K PNG about 25 MB)."""
MAX_TEXT_BYTES = 256 * 2**20
"""Largest CSV read, bytes."""
JPEG_START, JPEG_END = b"\xff\xd8\xff", b"\xff\xd9"
PNG_START, PNG_END = b"\x89PNG\r\n\x1a\n", b"IEND\xaeB`\x82"


def file_kind(mode: int) -> str:
    """"a FIFO", "a device", "a folder", "a socket" or "a regular file", from an ``st_mode``."""
    if stat.S_ISREG(mode):
        return "a regular file"
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "a folder" if stat.S_ISDIR(mode) else "a socket"


def read_regular_file(path: Path, cap: int, what: str = "file") -> bytes:
    """The bytes of ``path``: a regular file (symlinks followed) of at most ``cap`` bytes."""
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise BagError(f"{path}: {file_kind(st.st_mode)}, not a regular {what}; refused")
        if st.st_size > cap:
            raise BagError(f"{path}: {st.st_size} bytes, more than the {cap} bytes allowed "
                           f"for a {what}")
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))  # never blocks on a FIFO
        with os.fdopen(fd, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):  # replaced since the stat
                raise BagError(f"{path}: not a regular {what}; refused")
            data = fh.read(cap + 1)
    except OSError as exc:
        raise BagError(f"{path}: cannot read: {exc.strerror or why(exc)}") from None
    if len(data) > cap:
        raise BagError(f"{path}: more than the {cap} bytes allowed for a {what}")
    return data


def sniff(buf) -> str | None:
    """``"jpeg"`` or ``"png"`` from the first bytes of ``buf`` (bytes or uint8 array), else None."""
    head = bytes(buf[:8])
    if head.startswith(JPEG_START):
        return "jpeg"
    if head.startswith(PNG_START):
        return "png"
    return None


def complete(buf, kind: str) -> bool:
    """True when ``buf`` ends with the end marker of ``kind`` (trailing NUL padding allowed)."""
    tail = bytes(buf[-64:]).rstrip(b"\x00")
    return tail.endswith(JPEG_END if kind == "jpeg" else PNG_END)


def decode_bytes(buf, declared: str) -> tuple[np.ndarray | None, str]:
    """(BGR image or None, problem) of compressed bytes declared ``"jpeg"`` or ``"png"``."""
    buf = np.asarray(buf, np.uint8) if not isinstance(buf, np.ndarray) else buf
    if buf.size == 0:
        return None, "empty image data"
    kind = sniff(buf)
    if kind is None:
        return None, f"not {declared.upper()} data (no {declared.upper()} signature)"
    if kind != declared:
        return None, f"{kind.upper()} bytes labelled {declared.upper()}"
    if not complete(buf, kind):
        end = "FF D9 end-of-image marker" if kind == "jpeg" else "IEND chunk"
        return None, f"truncated {kind.upper()} (no {end})"
    img = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    if img is None:
        return None, f"{kind.upper()} data that cannot be decoded"
    return img, ""


def declared_kind(text: str) -> str:
    """``"png"`` or ``"jpeg"`` from a CompressedImage format field or a file suffix."""
    return "png" if "png" in text.lower() else "jpeg"


def read_image_file(path: Path) -> tuple[np.ndarray | None, bytes, str]:
    """(BGR image or None, the file's bytes, problem) of a .jpg / .jpeg / .png file."""
    data = read_regular_file(path, MAX_IMAGE_BYTES, "image file")
    img, problem = decode_bytes(np.frombuffer(data, np.uint8), declared_kind(path.suffix))
    return img, data, problem


def message_info(msg, msgtype: str, path: Path, topic: str) -> tuple[int, int, str]:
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
        raise BagError(f"{path}: {topic}: not a {msgtype} message: {why(exc)}") from None
    if h <= 0 or w <= 0 or step < w * RAW_ENCODINGS[enc] or n < h * step:
        raise BagError(f"{path}: {topic}: bad {enc} image {w}x{h} with step {step} and {n} bytes")
    if n != h * step:
        raise BagError(f"{path}: {topic}: {enc} image {w}x{h} with step {step} holds {n} bytes, "
                       f"not height x step = {h * step} (refusing to crop it)")
    return h, w, enc


def decode_message(msg, kind: str) -> np.ndarray:
    """(H, W, 3) uint8 BGR of a raw image message checked by :func:`message_info` (a view when
    bgr8)."""
    h, w, step, ch = int(msg.height), int(msg.width), int(msg.step), RAW_ENCODINGS[kind]
    a = np.asarray(msg.data[: h * step]).reshape(h, step)[:, : w * ch].reshape(h, w, ch)
    if kind == "bgr8":
        return a
    if kind == "rgb8":
        return a[..., ::-1]
    if kind == "mono8":
        return np.repeat(a, 3, axis=2)
    return a[..., :3] if kind == "bgra8" else a[..., 2::-1]


def decode_compressed(msg, path: Path, topic: str, stamp: int) -> np.ndarray:
    """(H, W, 3) BGR of a CompressedImage; BagError when it is not what its format says."""
    img, problem = decode_bytes(msg.data, declared_kind(str(msg.format)))
    if img is None:
        raise BagError(f"{path}: {topic}: image at stamp {stamp} ns cannot be decoded "
                       f"as {msg.format!r}: {problem}")
    return img

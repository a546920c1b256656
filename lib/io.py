"""Atomic file writes (a final name only ever holds a complete file) and the one file digest."""
from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from pathlib import Path

_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path, suffix: str = ""):
    """Yield a unique temporary path beside ``path``; on a clean exit it becomes ``path``.

    ``suffix`` keeps an extension that a writer needs (e.g. ".gif"). On an exception the
    temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{suffix}", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the file the usual mode
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write(path, data: bytes | str) -> Path:
    """Write ``data`` (bytes, or str as UTF-8) to ``path`` atomically."""
    if not isinstance(data, (bytes, str)):
        raise TypeError(f"{path}: atomic_write takes bytes or str, not {type(data).__name__}")
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    return Path(path)


def file_digest(path, length: int = 16) -> str:
    """The SHA-1 of a file's bytes, read in 1 MiB blocks, as the first ``length`` hex digits.

    The one content hash of the project: checkpoints, caches and manifests key on it.
    """
    h = hashlib.sha1()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:length]

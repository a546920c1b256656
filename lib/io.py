"""Atomic file writes (a final name only ever holds a complete file), output checks and locks,
and the one file digest.

Temporary files are named ``.<name>.<pid>.<random>.tmp[suffix]`` beside their final name; one
left by a killed process (its pid no longer running) is swept by the next atomic write in that
folder. :func:`check_writable` refuses an unusable output path before any work starts, and
:func:`output_lock` keeps two processes from writing the same output at once.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import os
import re
import tempfile
from pathlib import Path

from lib.errors import OutputError

_UMASK = os.umask(0)
os.umask(_UMASK)
_TMP_NAME = re.compile(r"^\..+\.(\d+)\.[A-Za-z0-9_]{8}\.tmp")
"""A temporary name of :func:`atomic_path`: ``.<name>.<pid>.<8 random chars>.tmp[suffix]``."""
_HELD: dict[str, list] = {}
"""Locks this process holds: lock-file path -> [file descriptor, depth] (re-entrant)."""


def pid_alive(pid: int) -> bool:
    """True when a process ``pid`` exists (perhaps another user's)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale_temps(folder) -> list[Path]:
    """Remove the :func:`atomic_path` temporary files in ``folder`` whose writer pid is dead."""
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        match = _TMP_NAME.match(entry.name)
        if match and int(match.group(1)) != os.getpid() and not pid_alive(int(match.group(1))):
            with contextlib.suppress(OSError):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed


def _os_reason(exc: OSError) -> str:
    """An OSError as a short reason ("Permission denied", "Is a directory"...)."""
    return exc.strerror or type(exc).__name__


def check_writable(path, what: str = "output") -> Path:
    """``path`` if a file can be written there, else an :class:`OutputError` naming the cause.

    Refused: an existing folder (or anything but a regular file) at ``path``, a parent that is
    a file, and a folder this process cannot create files in (read-only, no permission). The
    nearest existing folder is probed with a real temporary file; nothing is created.
    """
    path = Path(path)
    if path.exists() and not path.is_file():
        kind = "a folder" if path.is_dir() else "not a regular file"
        raise OutputError(f"{path}: the {what} path is {kind}; give a file path")
    parent = path.parent
    while not parent.exists():
        if parent.is_symlink():
            raise OutputError(f"{path}: {parent} is a broken symbolic link")
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"{path}: cannot write the {what} under {parent}, which is a file")
    try:
        fd, probe = tempfile.mkstemp(prefix=f".probe.{os.getpid()}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write the {what} in {parent} ({_os_reason(exc)})") from None
    os.close(fd)
    os.unlink(probe)
    return path


@contextlib.contextmanager
def atomic_path(path, suffix: str = ""):
    """Yield a unique temporary path beside ``path``; on a clean exit it becomes ``path``.

    ``suffix`` keeps an extension that a writer needs (e.g. ".gif"). On an exception the
    temporary file is removed and ``path`` is left as it was. The file is flushed to disk before
    the rename; stale temporary files of dead processes in the folder are swept first.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        sweep_stale_temps(path.parent)
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=f".tmp{suffix}",
                                    dir=path.parent)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write here ({_os_reason(exc)})") from None
    os.close(fd)
    tmp = Path(name)
    try:
        try:
            yield tmp
        except OSError as exc:
            if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS):
                raise OutputError(f"{path}: write failed ({_os_reason(exc)})") from None
            raise
        try:
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
            os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the file the usual mode
            os.replace(tmp, path)
        except OSError as exc:
            raise OutputError(f"{path}: cannot write here ({_os_reason(exc)})") from None
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write(path, data: bytes | str) -> Path:
    """Write ``data`` (bytes, or str as UTF-8) to ``path`` atomically."""
    if not isinstance(data, (bytes, str)):
        raise TypeError(f"{path}: atomic_write takes bytes or str, not {type(data).__name__}")
    with atomic_path(path) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    return Path(path)


def lock_path(path) -> Path:
    """The lock file of the output ``path`` (``x.pt`` -> ``x.pt.lock``)."""
    path = Path(path)
    return path.with_name(path.name + ".lock")


def _holder(fd: int) -> str:
    """The pid written in a lock file, as text ("?" when unreadable)."""
    with contextlib.suppress(OSError, ValueError):
        return str(int(os.pread(fd, 32, 0).decode().strip()))
    return "?"


def _acquire(lock: Path, path: Path, what: str) -> int:
    """An exclusive, non-blocking flock on ``lock`` (same inode as on disk), or an OutputError."""
    for _ in range(5):  # the holder may remove the file between our open and our flock
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666 & ~_UMASK)
        except OSError as exc:
            raise OutputError(f"{path}: cannot create the lock {lock} ({_os_reason(exc)})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _holder(fd)
            os.close(fd)
            raise OutputError(f"{path}: the {what} is in use by another run (pid {pid}, lock "
                              f"{lock.name}); wait for it to finish or choose another path") from None
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            return fd
        os.close(fd)
    raise OutputError(f"{path}: could not take the lock {lock.name} (it keeps changing)")


@contextlib.contextmanager
def output_lock(path, what: str = "output"):
    """Hold an exclusive lock on the output ``path`` for the block (re-entrant in one process).

    The lock is an ``fcntl.flock`` on ``<path>.lock`` holding the pid; a second process asking
    for it gets an :class:`OutputError` at once. The kernel drops the lock of a dead process, so
    a stale lock file is simply taken over; the file is removed when the lock is released.
    """
    path = Path(path)
    lock = lock_path(path)
    key = str(lock.absolute())
    if key in _HELD:
        _HELD[key][1] += 1
    else:
        try:
            lock.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"{path}: cannot create {lock.parent} ({_os_reason(exc)})") from None
        _HELD[key] = [_acquire(lock, path, what), 1]
    try:
        yield lock
    finally:
        _HELD[key][1] -= 1
        if _HELD[key][1] == 0:
            fd = _HELD.pop(key)[0]
            with contextlib.suppress(OSError):
                os.unlink(lock)  # still ours: we hold the flock on this inode
            os.close(fd)


def shown_path(path) -> str:
    """``path`` as messages name it: relative to the work dir (``runs/...``, ``data/...``) when it
    lies under it, else as given — so a notebook's output names no machine's folders."""
    from lib.config import work_dir

    try:
        return str(Path(path).resolve().relative_to(work_dir()))
    except ValueError:
        return str(path)


def file_digest(path, length: int = 16) -> str:
    """The SHA-1 of a file's bytes, read in 1 MiB blocks, as the first ``length`` hex digits.

    The one content hash of the project: checkpoints, caches and manifests key on it.
    """
    h = hashlib.sha1()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:length]

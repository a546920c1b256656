"""Atomic writes."""
import os
import stat

import pytest

from lib.io import atomic_write


def test_atomic_write_replaces_and_keeps_usual_mode(tmp_path):
    path = atomic_write(tmp_path / "sub" / "a.txt", "one")
    atomic_write(path, b"two")
    assert path.read_bytes() == b"two"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    assert [p.name for p in path.parent.iterdir()] == ["a.txt"]


def test_atomic_write_failure_leaves_old_file_and_no_temp(tmp_path):
    path = atomic_write(tmp_path / "a.txt", "old")
    with pytest.raises(TypeError):
        atomic_write(path, 12345)  # not bytes or str
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.txt"]

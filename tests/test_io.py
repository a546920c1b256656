"""Atomic writes (pid-named temporary files, stale ones swept), output checks and locks."""
import os
import signal
import stat
import subprocess
import sys

import pytest

import lib.io
from lib import config
from lib.errors import OutputError
from lib.io import (atomic_path, atomic_write, check_writable, lock_path, output_lock,
                    sweep_stale_temps)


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


def _dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_temp_names_carry_the_pid_and_stale_ones_are_swept(tmp_path):
    with atomic_path(tmp_path / "m.pt") as tmp:
        assert tmp.name.startswith(f".m.pt.{os.getpid()}.") and ".tmp" in tmp.name
        tmp.write_bytes(b"x")
    dead, alive = _dead_pid(), os.getppid()
    stale = tmp_path / f".m.pt.{dead}.abcd1234.tmp"
    live = tmp_path / f".m.pt.{alive}.abcd1234.tmp"
    other = tmp_path / ".notes.txt"
    for p in (stale, live, other):
        p.write_bytes(b"half")
    atomic_write(tmp_path / "n.txt", "new")  # any atomic write in the folder sweeps
    assert not stale.exists() and live.exists() and other.exists()
    assert sweep_stale_temps(tmp_path) == []


def test_kill_inside_a_save_leaves_no_final_name_and_the_temp_is_swept(tmp_path):
    target = tmp_path / "m.pt"
    atomic_write(target, "old")
    code = ("import os, signal, sys\nfrom lib.io import atomic_path\n"
            f"with atomic_path({str(target)!r}) as tmp:\n"
            "    tmp.write_bytes(b'half')\n    os.kill(os.getpid(), signal.SIGKILL)\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=config.ROOT, timeout=60)
    assert p.returncode == -signal.SIGKILL
    assert target.read_text() == "old"  # the final name never held the half file
    assert len(list(tmp_path.glob(".m.pt.*.tmp"))) == 1
    atomic_write(tmp_path / "other.txt", "x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.pt", "other.txt"]


@pytest.mark.parametrize("case", ["folder", "under_a_file", "read_only"])
def test_check_writable_refuses_in_one_line(tmp_path, monkeypatch, case):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir.pt").mkdir()
    path = {"folder": tmp_path / "adir.pt", "under_a_file": tmp_path / "afile" / "sub" / "m.pt",
            "read_only": tmp_path / "new" / "m.pt"}[case]
    if case == "read_only":
        def refuse(*args, **kwargs):
            raise PermissionError(13, "Permission denied")
        monkeypatch.setattr(lib.io.tempfile, "mkstemp", refuse)
    with pytest.raises(OutputError) as exc:
        check_writable(path, "checkpoint")
    text = str(exc.value)
    assert len(text.splitlines()) == 1 and str(path) in text
    assert {"folder": "is a folder", "under_a_file": "which is a file",
            "read_only": "Permission denied"}[case] in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir.pt", "afile"]  # nothing created
    monkeypatch.undo()
    assert check_writable(tmp_path / "ok" / "m.pt") == tmp_path / "ok" / "m.pt"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_check_writable_refuses_a_read_only_folder(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises(OutputError, match="ro.*Permission denied"):
            check_writable(folder / "m.pt")
    finally:
        folder.chmod(0o755)


def test_atomic_path_errors_are_output_errors(tmp_path):
    (tmp_path / "afile").write_text("x")
    with pytest.raises(OutputError, match=r"afile/m\.pt: cannot write here"):
        atomic_write(tmp_path / "afile" / "m.pt", "y")
    (tmp_path / "adir").mkdir()
    with pytest.raises(OutputError, match=r"adir: cannot write here"):
        atomic_write(tmp_path / "adir", "y")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "afile"]


_HOLD = ("import sys, time\nfrom lib.io import output_lock\n"
         "with output_lock(sys.argv[1]):\n    print('locked', flush=True)\n    time.sleep(60)\n")


def test_output_lock_is_exclusive_reentrant_and_survives_a_dead_holder(tmp_path):
    out = tmp_path / "m.pt"
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], cwd=config.ROOT,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(OutputError, match=rf"m\.pt: the output is in use by another run "
                                              rf"\(pid {holder.pid}, lock m\.pt\.lock\)"):
            with output_lock(out):
                pass
    finally:
        holder.kill()  # SIGKILL: its lock file stays, its flock goes
        holder.wait()
    assert lock_path(out).exists()
    with output_lock(out) as lock:
        with output_lock(out):  # re-entrant in one process
            assert lock.read_text().strip() == str(os.getpid())
        assert lock.exists()
    assert list(tmp_path.iterdir()) == []  # released: the lock file is gone


def test_progress_bars_are_off_when_racecar_progress_is_0(monkeypatch):
    from lib.progress import tqdm

    monkeypatch.setenv("RACECAR_PROGRESS", "0")
    assert tqdm(range(3)).disable is True
    monkeypatch.setenv("RACECAR_PROGRESS", "1")
    bar = tqdm(range(3))                  # pytest's stderr is no terminal
    assert bar.disable is False and bar.leave is False and bar.mininterval == 5.0
    bar.close()


def test_shown_path_is_relative_to_the_work_dir(tmp_path, monkeypatch):
    monkeypatch.setenv(config.WORKDIR_ENV, str(tmp_path))
    assert lib.io.shown_path(tmp_path / "runs" / "x.pt") == os.path.join("runs", "x.pt")
    outside = tmp_path.parent / "elsewhere.pt"
    assert lib.io.shown_path(outside) == str(outside)

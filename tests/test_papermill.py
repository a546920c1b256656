"""papermill's -p PROFILE decides for a whole notebook: every part runs in that profile."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys

import nbformat

from lib import config


def seed_smoke_caches(src, dst) -> list[str]:
    """Copy the smoke profile's recorded sets and closed-loop runs from work dir ``src`` into
    ``dst`` (what exists of ``data/smoke`` and ``runs/closed_loop/*-smoke.json``); the names
    copied. Only smoke files move, so a part of the notebook run in another profile still
    writes its own files under ``dst`` and the checks below still see it."""
    copied = []
    if (src / "data" / "smoke").is_dir():
        shutil.copytree(src / "data" / "smoke", dst / "data" / "smoke")
        copied.append("data/smoke")
    runs = sorted((src / "runs" / "closed_loop").glob("*-smoke.json"))
    if runs:
        (dst / "runs" / "closed_loop").mkdir(parents=True)
        for path in runs:
            shutil.copy2(path, dst / "runs" / "closed_loop" / path.name)
            copied.append(f"runs/closed_loop/{path.name}")
    return copied


def test_seed_smoke_caches_copies_smoke_files_only(tmp_path):
    src, dst = tmp_path / "src", tmp_path / "dst"
    (src / "data" / "smoke" / "pd_train").mkdir(parents=True)
    (src / "data" / "smoke" / "manifest.json").write_text("{}")
    (src / "data" / "default").mkdir(parents=True)
    (src / "runs" / "closed_loop").mkdir(parents=True)
    for name in ("PD-smoke.json", "PD-default.json"):
        (src / "runs" / "closed_loop" / name).write_text("{}")
    dst.mkdir()
    assert seed_smoke_caches(src, dst) == ["data/smoke", "runs/closed_loop/PD-smoke.json"]
    assert (dst / "data" / "smoke" / "manifest.json").is_file()
    assert not (dst / "data" / "default").exists()
    assert [p.name for p in (dst / "runs" / "closed_loop").iterdir()] == ["PD-smoke.json"]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert seed_smoke_caches(tmp_path / "nothing", empty) == [] and not any(empty.iterdir())


def test_papermill_profile_parameter_reaches_every_part(tmp_path):
    # the smoke sets and runs that nbval's pass over the notebooks (run first) left in the work
    # dir are read back here instead of being recorded a second time
    seeded = seed_smoke_caches(config.work_dir(), tmp_path)
    env = {**os.environ, "RACECAR_PROFILE": "default", "RACECAR_WORKDIR": str(tmp_path),
           "RACECAR_PROGRESS": "0", "MPLBACKEND": "Agg"}
    env.pop("RACECAR_REAL_DATA", None)               # the real-data parts skip: faster
    out = tmp_path / "out.ipynb"
    nb = config.ROOT / "notebooks" / "01_pd_baseline.ipynb"
    subprocess.run([sys.executable, "-m", "papermill", str(nb), str(out), "-p", "PROFILE", "smoke",
                    "-k", "python3", "--cwd", str(nb.parent), "--no-progress-bar"],
                   env=env, check=True, capture_output=True, timeout=900)
    text = "\n".join(o.get("text", "") for c in nbformat.read(out, as_version=4).cells
                     for o in c.get("outputs", []))
    assert "profile smoke" in text and "profile default" not in text
    if "data/smoke" in seeded:        # the seeded sets were read back, not recorded again
        assert "data sets: 0 computed now, 1 read back" in text
    else:                             # the run recorded them itself
        assert (tmp_path / "data" / "smoke" / "manifest.json").is_file()
    assert not (tmp_path / "data" / "default").exists()
    assert (tmp_path / "reports" / "smoke").is_dir() and not (tmp_path / "reports" / "default").exists()
    assert not (tmp_path / "runs" / "closed_loop").exists() or all(
        p.name.endswith("-smoke.json") for p in (tmp_path / "runs" / "closed_loop").iterdir())

"""papermill's -p PROFILE decides for a whole notebook: every part runs in that profile."""
from __future__ import annotations

import os
import subprocess
import sys

import nbformat

from lib import config


def test_papermill_profile_parameter_reaches_every_part(tmp_path):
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
    assert (tmp_path / "data" / "smoke").is_dir() and not (tmp_path / "data" / "default").exists()
    assert (tmp_path / "reports" / "smoke").is_dir() and not (tmp_path / "reports" / "default").exists()
    assert not (tmp_path / "runs" / "closed_loop").exists() or all(
        p.name.endswith("-smoke.json") for p in (tmp_path / "runs" / "closed_loop").iterdir())

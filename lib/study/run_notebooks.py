"""The main job: execute every notebook in ``notebooks/`` in order, saving each in place.

``python -m lib.study.run_notebooks [--profile NAME] [NOTEBOOK ...]``. The profile is passed to the
kernels through ``RACECAR_PROFILE``; figures and tables land in ``reports/`` as the notebooks
write them. A notebook that fails is saved with its error under ``<name>.failed.ipynb`` and the
job stops with exit code 1; the committed notebook is left as it was.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from lib import config
from lib.config import ROOT, get_profile
from lib.errors import RacecarError
from lib.io import atomic_write
from lib.progress import PROGRESS_ENV


def notebooks(folder: Path = ROOT / "notebooks") -> list[Path]:
    """The notebooks to run, in the order of their file names (01_, 02_, ...)."""
    return sorted(p for p in folder.glob("[0-9][0-9]_*.ipynb") if ".failed" not in p.name)


def run_one(path: Path, timeout_s: int = 3600) -> float:
    """Execute ``path`` in place with a fresh kernel; return the wall time in seconds."""
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(nb, timeout=timeout_s, kernel_name="python3",
                            resources={"metadata": {"path": str(path.parent)}})
    start = time.perf_counter()
    try:
        client.execute()
    except Exception:  # a cell error, but also a cell timeout or a dead kernel
        nbformat.write(nb, path.with_suffix(".failed.ipynb"))
        raise
    atomic_write(path, nbformat.writes(nb) + "\n")
    path.with_suffix(".failed.ipynb").unlink(missing_ok=True)
    return time.perf_counter() - start


def main(argv: list[str] | None = None) -> int:
    """Run the notebooks; return the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default=None, help="smoke | default | paper")
    parser.add_argument("--cell-timeout", type=int, default=None,
                        help="seconds one cell may run (default: 1 h; 24 h in the paper profile)")
    parser.add_argument("notebooks", nargs="*", type=Path, help="default: all, in order")
    args = parser.parse_args(argv)
    try:
        profile = get_profile(args.profile)
    except RacecarError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    timeout = args.cell_timeout or (86400 if profile.name == "paper" else 3600)
    missing = [p for p in args.notebooks if not p.is_file()]
    if missing:
        print(f"error: {missing[0]}: no such notebook", file=sys.stderr)
        return 2
    config.set_profile(profile.name)
    os.environ[PROGRESS_ENV] = "0"          # executed notebooks keep no progress bars
    config.reports_dir().mkdir(parents=True, exist_ok=True)
    paths = args.notebooks or notebooks()
    if not paths:
        print("no notebooks found in notebooks/")
        return 0
    total = 0.0
    for path in paths:
        print(f"[{profile.name}] running {path.name} ...", flush=True)
        try:
            seconds = run_one(path, timeout)
        except Exception as exc:  # noqa: BLE001 - report and stop the job
            print(f"FAILED {path.name}: {str(exc).strip().splitlines()[-1] if str(exc).strip() else exc}"
                  f"\n  (executed copy with the error: {path.with_suffix('.failed.ipynb').name})",
                  file=sys.stderr)
            return 1
        total += seconds
        print(f"  done in {seconds / 60:.1f} min", flush=True)
    print(f"all {len(paths)} notebook(s) done in {total / 60:.1f} min; figures and tables in {config.reports_dir()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

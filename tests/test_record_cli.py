"""python -m lib record-sets: the profile's sets as bags under --out, reused, one JSON last line."""
from __future__ import annotations

import json

import numpy as np
import pytest

from lib import config
from lib.cli import main
from lib.data.sources import load_logs


def test_record_sets_writes_then_reuses_and_prints_json(tmp_path, capsys):
    out = tmp_path / "sets"
    assert main(["record-sets", "--out", str(out), "--profile", "smoke"]) == 0
    sets = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert list(sets) == ["pd_train", "pd_test", "human_ccw", "human_cw"]
    assert (out / "manifest.json").is_file()
    smoke = config.PROFILES["smoke"]
    want = {"pd_train": smoke.pd_train_frames, "pd_test": smoke.pd_test_frames,
            "human_ccw": smoke.human_frames, "human_cw": smoke.human_frames}
    for name, paths in sets.items():
        logs = load_logs(paths)
        cams = np.concatenate([lg.camera for lg in logs])
        assert np.sum(cams == "left") == np.sum(cams == "right") == want[name]   # both lenses
    stamp = (out / "manifest.json").stat().st_mtime_ns
    assert main(["record-sets", "--out", str(out), "--profile", "smoke"]) == 0   # up to date
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == sets
    assert (out / "manifest.json").stat().st_mtime_ns == stamp


def _exit_code(argv) -> int:
    """main(argv), with argparse's SystemExit turned into its code."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


@pytest.mark.parametrize("args,message", [
    (["--out", "{file}"], "--out must be a folder"),
    (["--out", "{dir}", "--track", "no-such-track"], "no such track file"),
    (["--out", "{dir}", "--profile", "huge"], "invalid choice"),
])
def test_record_sets_bad_arguments_are_one_line(tmp_path, capsys, args, message):
    (tmp_path / "f").write_text("x")
    args = [a.format(file=tmp_path / "f", dir=tmp_path / "d") for a in args]
    assert _exit_code(["record-sets", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1] and "Traceback" not in "\n".join(err)
    assert not (tmp_path / "d").exists()

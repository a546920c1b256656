"""Issue 15, one test family per class: resume into this run's checkpoint only (2), one run per
output (3), no NaN checkpoint or JSON (4), output paths checked first (9), the checkpoint schema
(10), bounded CLI numbers (11), Ctrl-C / SIGTERM (13), checkpoint messages (16)."""
from __future__ import annotations

import json
import math
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
from torch import nn
from torch.utils.data import TensorDataset

import lib.io
from lib import config
from lib.cli import main
from lib.cli import evaluate as cli_evaluate
from lib.cli import train as cli_train
from lib.data import DriveLogWriter
from lib.errors import CheckpointError
from lib.learning import train as train_mod
from lib.learning.train import last_state_path, read_state, train_model
from lib.models import build_model
from lib.models.checkpoint import load_checkpoint, read_checkpoint, save_checkpoint

HW = (8, 10)
META = {"model_name": "tiny", "model_cfg": {},
        "preprocess": {"input_hw": list(HW), "mean": [0.0] * 3, "std": [1.0] * 3, "seq_len": 1}}


def Tiny():
    """(B, 1, 3, H, W) -> (B,): one linear layer."""
    return nn.Sequential(nn.Flatten(1), nn.Linear(3 * HW[0] * HW[1], 1), nn.Flatten(0))


def tiny_run(out, epochs, seed=0, **kw):
    """Train Tiny for ``epochs`` into ``out`` (a fresh model object, weights from ``seed``)."""
    config.seed_everything(seed)
    g = torch.Generator().manual_seed(0)
    x = torch.rand(40, 1, 3, *HW, generator=g)
    y = 0.3 * x[:, 0, 0].mean(dim=(1, 2)) - 0.1
    return train_model(Tiny(), TensorDataset(x[:32], y[:32]), TensorDataset(x[32:], y[32:]),
                       epochs=epochs, batch_size=8, lr=1e-2, seed=seed, out=out, progress=False,
                       meta=META, **kw)


def one_line(capsys, *words) -> str:
    """The single stderr line of the last command, checked for ``words`` and no traceback."""
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert str(w) in err, (w, err)
    return err


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """A 30-frame left-lens sqlite3 bag of 640x360 noise frames with a steering signal."""
    path = tmp_path_factory.mktemp("bag") / "bag"
    rng = np.random.default_rng(0)
    t0 = 1_700_000_000 * 10**9
    with DriveLogWriter(path, "sqlite3") as w:
        for i in range(30):
            t = t0 + i * int(config.DT * 1e9)
            w.write_steering(t - 5_000_000, float(0.3 * math.sin(i / 5)), config.SPEED_LOW)
            w.write_image("left", t, rng.integers(0, 256, (config.FRAME_H, config.FRAME_W, 3),
                                                  dtype=np.uint8))
    return path


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """A valid, untrained cnn_lstm checkpoint (the smoke input size, T=3) and its raw dict."""
    path = tmp_path_factory.mktemp("ckpt") / "good.pt"
    torch.manual_seed(0)
    model = build_model("cnn_lstm", input_hw=list(config.PROFILES["smoke"].seq_input))
    save_checkpoint(path, model, model_name="cnn_lstm", model_cfg=model.cfg,
                    preprocess={"input_hw": list(model.input_hw), "mean": [100.0] * 3,
                                "std": [50.0] * 3, "seq_len": model.seq_len})
    return path, torch.load(path, weights_only=True)


def variant(good, tmp_path, name, **changes):
    """``good``'s checkpoint with top-level, ``pre_*`` (preprocess) or ``cfg_*`` fields changed."""
    raw = good[1]
    ck = {**raw, "preprocess": dict(raw["preprocess"]), "model_cfg": dict(raw["model_cfg"])}
    for key, value in changes.items():
        part = {"pre_": ck["preprocess"], "cfg_": ck["model_cfg"]}.get(key[:4], ck)
        part[key[4:] if part is not ck else key] = value
    path = tmp_path / f"{name}.pt"
    torch.save(ck, path)
    return path


# --- 2: resume only from state this run wrote ------------------------------------------------

def test_resume_only_into_this_runs_checkpoint(tmp_path, capsys):
    a, b = tmp_path / "a" / "m.pt", tmp_path / "b" / "m.pt"
    tiny_run(a, 1)
    tiny_run(b, 1, seed=7)
    run_a = read_state(last_state_path(a))["run_id"]
    assert run_a and read_checkpoint(a)["run_id"] == run_a != read_checkpoint(b)["run_id"]
    shutil.copy(b, a)  # another run's same-model checkpoint beside a's state
    foreign = a.read_bytes()
    with pytest.raises(CheckpointError, match=r"a/m\.pt: not written by the run saved in "
                                              r"m\.last\.pt.*--fresh"):
        tiny_run(a, 2)
    assert a.read_bytes() == foreign  # refused, and the foreign file is untouched
    assert tiny_run(a, 2, resume=False).epochs_run == [1, 2]
    assert tiny_run(a, 3).resumed_from == 2  # its own checkpoint: resumes


def _strip_run_ids(*paths):
    """Rewrite files as versions before run ids wrote them."""
    for path in paths:
        torch.save({k: v for k, v in torch.load(path, weights_only=True).items() if k != "run_id"},
                   path)


def test_files_without_run_ids_resume_by_their_history(tmp_path):
    a, b = tmp_path / "a" / "m.pt", tmp_path / "b" / "m.pt"
    tiny_run(a, 1)
    tiny_run(b, 1, seed=7)
    _strip_run_ids(a, last_state_path(a), b)
    assert tiny_run(a, 2).resumed_from == 1  # its history is a prefix of the state's
    _strip_run_ids(a, last_state_path(a))
    shutil.copy(b, a)
    with pytest.raises(CheckpointError, match="not written by the run"):
        tiny_run(a, 3)


def test_missing_checkpoint_restart_is_said(tmp_path, capsys):
    out = tmp_path / "m.pt"
    tiny_run(out, 1)
    out.unlink()  # the state's checkpoint is gone: start afresh, and say so
    capsys.readouterr()
    res = tiny_run(out, 2)
    assert res.resumed_from == 0 and res.epochs_run == [1, 2]
    text = capsys.readouterr().out
    assert "m.pt: missing" in text and "starting afresh" in text


# --- 3: one run per output --------------------------------------------------------------------

_HOLD = ("import sys, time\nfrom lib.io import output_lock\n"
         "with output_lock(sys.argv[1], 'checkpoint'):\n    print('locked', flush=True)\n"
         "    time.sleep(60)\n")


def test_second_train_on_one_out_is_refused(tmp_path, bag, capsys, monkeypatch):
    out = tmp_path / "m.pt"
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], cwd=config.ROOT,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        monkeypatch.setattr(train_mod, "load_logs", _no_work)
        assert main(["train", "--model", "cnn_lstm", "--data", str(bag), "--out", str(out),
                     "--epochs", "1", "--quiet"]) == 2
        one_line(capsys, out, "in use by another run", f"pid {holder.pid}")
        assert not out.exists()
    finally:
        holder.kill()  # a dead holder: its stale lock file is taken over
        holder.wait()
    monkeypatch.undo()
    assert main(["train", "--model", "cnn_lstm", "--data", str(bag), "--out", str(out),
                 "--epochs", "1", "--quiet"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.last.pt", "m.pt"]  # no lock left


# --- 4: NaN checkpoints refused, JSON never NaN -----------------------------------------------

def _first_float(raw):
    return next(k for k, v in raw["state_dict"].items() if v.is_floating_point())


@pytest.mark.parametrize("case,field", [
    ("nan_weights", "state_dict["), ("inf_weights", "state_dict["),
    ("zero_std", "preprocess.std"), ("nan_std", "preprocess.std"),
    ("nan_saturation", "label_saturation"), ("nan_mean", "preprocess.mean"),
])
def test_non_finite_checkpoints_refused_by_evaluate_json(good, bag, tmp_path, capsys, case, field):
    sd, key = dict(good[1]["state_dict"]), _first_float(good[1])
    changes = {
        "nan_weights": {"state_dict": {**sd, key: torch.full_like(sd[key], math.nan)}},
        "inf_weights": {"state_dict": {**sd, key: torch.full_like(sd[key], math.inf)}},
        "zero_std": {"pre_std": [0.0, 0.0, 0.0]}, "nan_std": {"pre_std": [50.0, math.nan, 50.0]},
        "nan_saturation": {"label_saturation": math.nan},
        "nan_mean": {"pre_mean": [math.nan] * 3},
    }[case]
    path = variant(good, tmp_path, case, **changes)
    assert main(["evaluate", "--model", str(path), "--data", str(bag), "--json"]) == 2
    one_line(capsys, path, field)


def test_finite_weights_with_non_finite_predictions_refused(good, bag, tmp_path, capsys):
    sd, key = dict(good[1]["state_dict"]), _first_float(good[1])  # the first convolution:
    # its outputs overflow to inf, the next layers' to NaN
    path = variant(good, tmp_path, "overflow", state_dict={**sd, key: torch.full_like(sd[key], 1e38)})
    assert main(["evaluate", "--model", str(path), "--data", str(bag), "--json"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and "NaN" not in out.out
    assert "predicts NaN or infinite steering" in out.err and len(out.err.strip().splitlines()) == 1


def test_json_output_never_holds_nan(good, bag, capsys, monkeypatch):
    monkeypatch.setattr(cli_evaluate, "evaluate_checkpoint",
                        lambda *a, **k: {"mse": math.nan, "n": 3, "model_name": "x"})
    assert main(["evaluate", "--model", str(good[0]), "--data", str(bag), "--json"]) == 2
    out = capsys.readouterr()
    assert out.out == "" and "NaN or infinite" in out.err and len(out.err.splitlines()) == 1
    monkeypatch.undo()
    assert main(["evaluate", "--model", str(good[0]), "--data", str(bag), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)  # strict JSON
    assert m["n"] == 28 and math.isfinite(m["mse"])


# --- 9: output paths checked before any work --------------------------------------------------

def _no_work(*args, **kwargs):
    raise AssertionError("the data were read before the output path was checked")


@pytest.mark.parametrize("case", ["folder", "under_a_file", "read_only", "state_is_a_folder",
                                  "not_pt", "a_state_name"])
def test_bad_train_out_fails_before_any_work(tmp_path, bag, capsys, monkeypatch, case):
    (tmp_path / "afile").write_text("x")
    out = {"folder": tmp_path / "dir.pt", "under_a_file": tmp_path / "afile" / "m.pt",
           "read_only": tmp_path / "ro" / "m.pt", "state_is_a_folder": tmp_path / "s.pt",
           "not_pt": tmp_path / "m.txt", "a_state_name": tmp_path / "m.last.pt"}[case]
    (tmp_path / "dir.pt").mkdir()
    (tmp_path / "s.last.pt").mkdir()
    if case == "read_only":
        def refuse(*args, **kwargs):
            raise PermissionError(13, "Permission denied")
        monkeypatch.setattr(lib.io.tempfile, "mkstemp", refuse)
    monkeypatch.setattr(train_mod, "load_logs", _no_work)
    t0 = time.perf_counter()
    assert main(["train", "--model", "cnn_lstm", "--data", str(bag), "--out", str(out),
                 "--epochs", "1", "--quiet"]) == 2
    assert time.perf_counter() - t0 < 5
    named = tmp_path / "s.last.pt" if case == "state_is_a_folder" else out
    one_line(capsys, named, {"folder": "is a folder", "under_a_file": "which is a file",
                           "read_only": "Permission denied", "state_is_a_folder": "is a folder",
                           "not_pt": "must end in .pt", "a_state_name": "training state"}[case])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "dir.pt", "s.last.pt"]


# --- 10: the whole checkpoint schema, on load -------------------------------------------------

BAD_FIELDS = {
    "std_text": ({"pre_std": "abc"}, "preprocess.std"),
    "hw_negative": ({"pre_input_hw": [-1, 5]}, "preprocess.input_hw"),
    "preprocess_null": ({"preprocess": None}, "preprocess"),
    "hw_huge": ({"pre_input_hw": [100000, 100000]}, "preprocess.input_hw"),
    "hw_float": ({"pre_input_hw": [1e5, 1e5]}, "preprocess.input_hw"),
    "saturation_text": ({"label_saturation": "x"}, "label_saturation"),
    "saturation_negative": ({"label_saturation": -0.3}, "label_saturation"),
    "seq_len_zero": ({"pre_seq_len": 0}, "preprocess.seq_len"),
    "seq_len_huge": ({"pre_seq_len": 10**6}, "preprocess.seq_len"),
    "mean_short": ({"pre_mean": [1.0, 2.0]}, "preprocess.mean"),
    "hw_mismatch": ({"pre_input_hw": [33, 100]}, "preprocess.input_hw"),
    "cfg_hw_huge": ({"cfg_input_hw": [100000, 100000]}, "model_cfg.input_hw"),
    "cfg_text": ({"model_cfg": "big"}, "model_cfg"),
    "state_dict_list": ({"state_dict": [1, 2]}, "state_dict"),
    "history_text": ({"history": "x"}, "history"),
    "model_name_int": ({"model_name": 3}, "model_name"),
}


@pytest.mark.parametrize("case", sorted(BAD_FIELDS))
@pytest.mark.parametrize("command", ["evaluate", "drive"])
def test_bad_checkpoint_fields_are_one_line(good, bag, tmp_path, capsys, case, command):
    changes, field = BAD_FIELDS[case]
    path = variant(good, tmp_path, case, **changes)
    argv = (["evaluate", "--model", str(path), "--data", str(bag)] if command == "evaluate" else
            ["drive", "--controller", f"model:{path}", "--track", "oval", "--max-time", "1"])
    assert main(argv) == 2
    one_line(capsys, path, f"field {field}")


def test_node_solver_steps_are_bounded(tmp_path):
    torch.manual_seed(0)
    model = build_model("cnn_node", input_hw=[66, 200], mode="b", method="euler")
    path = tmp_path / "node.pt"
    save_checkpoint(path, model, model_name="cnn_node",
                    model_cfg={**model.cfg, "step_size": 1e-9}, preprocess={
                        "input_hw": [66, 200], "mean": [1.0] * 3, "std": [1.0] * 3, "seq_len": 3})
    with pytest.raises(CheckpointError, match=r"node\.pt: bad checkpoint field model_cfg\.step_size"):
        load_checkpoint(path)


# --- 11: bounded numbers on the command line --------------------------------------------------

TRAIN = ["train", "--model", "cnn", "--data", "x", "--out", "y.pt"]


@pytest.mark.parametrize("argv,words", [
    (TRAIN + ["--seed", "-1"], "0..4294967295"), (TRAIN + ["--seed", "1e20"], "not an integer"),
    (TRAIN + ["--seed", str(2**32)], "0..4294967295"), (TRAIN + ["--epochs", "0"], "1..10000"),
    (TRAIN + ["--epochs", "-3"], "1..10000"),
    (["bench", "models", "--threads", "-1"], "1..64"), (["bench", "models", "--threads", "0"], "1..64"),
    (["bench", "sim", "--threads", "65"], "1..64"), (["bench", "sim", "--frames", "0"], "--frames"),
    (["bench", "sim", "--frames", "-5"], "--frames"), (["bench", "models", "--frames", "x"], "integer"),
])
def test_bad_numbers_are_one_line_usage_errors(capsys, argv, words):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = one_line(capsys, words, "error")
    assert "max_time" not in err


@pytest.mark.parametrize("bench,frames", [("sim", 1), ("data", 5000), ("models", 20000), ("engines", 20000),
                                          ("grid", 17)])
def test_bench_frames_are_bounded_per_benchmark(capsys, bench, frames):
    assert main(["bench", bench, "--frames", str(frames)]) == 2
    one_line(capsys, f"bench {bench} --frames {frames}: must be in")


@pytest.mark.parametrize("seed", [-1, 2**32, 1e20, True])
def test_train_seed_is_checked_in_the_library(tmp_path, seed):
    x = torch.zeros(4, 1, 3, *HW)
    data = TensorDataset(x, torch.zeros(4))
    with pytest.raises(train_mod.ConfigError, match=r"must be an integer in 0\.\.4294967295"):
        train_model(Tiny(), data, data, epochs=1, batch_size=2, lr=1e-2, seed=seed,
                    out=tmp_path / "m.pt", progress=False, meta=META)
    assert list(tmp_path.iterdir()) == []


# --- 13: Ctrl-C and SIGTERM -------------------------------------------------------------------

@pytest.mark.parametrize("delay", [0.5, 0.9])  # Python is up; lib.cli imports for ~1.4 s
def test_ctrl_c_while_importing_is_one_line(delay):
    p = subprocess.Popen([sys.executable, "-m", "lib", "evaluate", "--model", "x.pt", "--data", "y"],
                         cwd=config.ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and err.strip() == "interrupted", err


def test_sigterm_during_training_cleans_up(tmp_path, bag):
    out = tmp_path / "m.pt"
    p = subprocess.Popen([sys.executable, "-m", "lib", "train", "--model", "cnn_lstm", "--data",
                          str(bag), "--out", str(out), "--epochs", "10000", "--profile", "smoke"],
                         cwd=config.ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 90
    while not last_state_path(out).exists() and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.05)
    assert last_state_path(out).exists(), p.communicate()
    time.sleep(0.3)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143 and err.strip() == "interrupted (SIGTERM)", err
    assert sorted(q.name for q in tmp_path.iterdir()) == ["m.last.pt", "m.pt"]  # no .tmp, no .lock
    assert read_checkpoint(out, "cnn_lstm")["run_id"] == read_state(last_state_path(out))["run_id"]


def test_main_restores_the_sigterm_handler(capsys):
    before = signal.getsignal(signal.SIGTERM)
    assert main(["evaluate", "--model", "nowhere.pt", "--data", "x"]) == 2
    assert signal.getsignal(signal.SIGTERM) is before


# --- 16: checkpoint messages ------------------------------------------------------------------

def test_a_folder_as_checkpoint(tmp_path, capsys, bag):
    (tmp_path / "m.pt").mkdir()
    assert main(["evaluate", "--model", str(tmp_path / "m.pt"), "--data", str(bag)]) == 2
    one_line(capsys, "m.pt", "is a folder, not a checkpoint file")


@pytest.mark.parametrize("how,words", [
    ("missing", "missing tensor"), ("unexpected", "unexpected tensor 'extra.weight'"),
    ("shape", "has shape [2, 2], the model expects"),
])
def test_weight_mismatch_names_the_tensor(good, tmp_path, how, words):
    sd = dict(good[1]["state_dict"])
    key = "fc.weight"
    if how == "missing":
        sd.pop(key)
        words = f"missing tensor {key!r}"
    elif how == "unexpected":
        sd["extra.weight"] = torch.zeros(1)
    else:
        sd[key] = torch.zeros(2, 2)
        words = f"tensor {key!r} {words}"
    path = variant(good, tmp_path, how, state_dict=sd)
    with pytest.raises(CheckpointError, match="do not fit") as exc:
        load_checkpoint(path)
    assert words in str(exc.value) and str(path) in str(exc.value)


def test_training_state_without_its_checkpoint_gives_the_resume_hint(tmp_path, capsys, bag):
    out = tmp_path / "m.pt"
    tiny_run(out, 1)
    out.unlink()
    assert main(["evaluate", "--model", str(out), "--data", str(bag)]) == 2
    one_line(capsys, out, "m.last.pt", "resume it with", f"--out {out}")
    assert main(["evaluate", "--model", str(last_state_path(out)), "--data", str(bag)]) == 2
    one_line(capsys, "m.last.pt", "a resumable training state, not a checkpoint", "same --out")


class _System:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


@pytest.mark.parametrize("kind", ["torch_zip", "bare_pickle"])
def test_code_bearing_pickle_is_refused_as_unsafe(good, tmp_path, capsys, bag, kind):
    marker = tmp_path / "ran"
    path = tmp_path / "evil.pt"
    if kind == "torch_zip":
        torch.save({**good[1], "extra": _System(marker)}, path)
    else:
        path.write_bytes(pickle.dumps(_System(marker)))
    for argv in (["evaluate", "--model", str(path), "--data", str(bag)],
                 ["drive", "--controller", f"model:{path}", "--track", "oval", "--max-time", "1"]):
        assert main(argv) == 2
        err = one_line(capsys, path, "refused: not a plain tensor checkpoint (weights_only)")
        assert "corrupt" not in err
    assert not marker.exists()  # never executed


def test_cli_bars_only_on_a_terminal(good, bag, monkeypatch, capsys):
    seen = []
    result = {"mse": 0.0, "rmse_deg": 0.0, "within_5deg": 100.0, "n": 1, "model_name": "x", "data": "d"}
    monkeypatch.setattr(cli_evaluate, "evaluate_checkpoint",
                        lambda *a, progress, **k: seen.append(progress) or result)
    monkeypatch.setattr(cli_train, "fit", lambda *a, progress, **k: seen.append(progress) or 1 / 0)
    for terminal in (False, True):
        if terminal:  # capsys' stderr is not a terminal: patch one in
            monkeypatch.setattr(cli_evaluate, "interactive", lambda: True)
            monkeypatch.setattr(cli_train, "interactive", lambda: True)
        assert main(["evaluate", "--model", str(good[0]), "--data", str(bag)]) == 0
        with pytest.raises(ZeroDivisionError):
            main(["train", "--model", "cnn", "--data", str(bag), "--out", "x.pt"])
    assert seen == [False, False, True, True] and capsys.readouterr().err == ""

"""lib.study.run_notebooks: which notebooks run, in place on success, a .failed copy on failure."""
from __future__ import annotations

import nbformat
from nbclient.exceptions import CellExecutionError, DeadKernelError
import pytest

from lib.study import run_notebooks
from lib.study.run_notebooks import main, notebooks, run_one


def write_notebook(path, *sources):
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# a test notebook")]
    nb.cells += [nbformat.v4.new_code_cell(src) for src in sources]
    nbformat.write(nb, path)
    return path


def test_notebooks_order_and_skip(tmp_path):
    for name in ("10_last.ipynb", "02_b.ipynb", "01_a.ipynb", "01_a.failed.ipynb", "README.md",
                 "scratch.ipynb", "1_short.ipynb", ".02_b.ipynb.tmp"):
        (tmp_path / name).write_text("{}")
    assert [p.name for p in notebooks(tmp_path)] == ["01_a.ipynb", "02_b.ipynb", "10_last.ipynb"]
    assert notebooks(tmp_path / "missing") == []


def test_run_one_executes_in_place(tmp_path):
    path = write_notebook(tmp_path / "01_ok.ipynb", "import os\nprint('hello', 6 * 7)",
                          "open('cwd.txt', 'w').write(os.getcwd())")
    (tmp_path / "01_ok.failed.ipynb").write_text("{}")  # a stale failure is cleared
    seconds = run_one(path, timeout_s=120)
    assert seconds > 0
    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert [c.execution_count for c in code] == [1, 2]
    out = code[0].outputs
    assert len(out) == 1 and out[0].output_type == "stream" and out[0].text == "hello 42\n"
    assert (tmp_path / "cwd.txt").read_text() == str(tmp_path)  # runs in the notebook's folder
    assert sorted(p.name for p in tmp_path.iterdir()) == ["01_ok.ipynb", "cwd.txt"]


def test_run_one_failure_keeps_original_and_writes_failed_copy(tmp_path):
    path = write_notebook(tmp_path / "02_bad.ipynb", "print('before')",
                          "raise ValueError('boom in cell 2')", "print('never')")
    original = path.read_bytes()
    with pytest.raises(CellExecutionError, match="boom in cell 2"):
        run_one(path, timeout_s=120)
    assert path.read_bytes() == original
    failed = nbformat.read(tmp_path / "02_bad.failed.ipynb", as_version=4)
    code = [c for c in failed.cells if c.cell_type == "code"]
    assert code[0].outputs[0].text == "before\n"
    assert code[1].outputs[0].output_type == "error" and code[1].outputs[0].ename == "ValueError"
    assert code[2].outputs == [] and code[2].execution_count is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["02_bad.failed.ipynb", "02_bad.ipynb"]


def test_run_one_dead_kernel_also_writes_failed_copy(tmp_path):
    path = write_notebook(tmp_path / "03_dies.ipynb", "print('alive')", "import os\nos._exit(3)")
    original = path.read_bytes()
    with pytest.raises(DeadKernelError, match="[Kk]ernel died"):
        run_one(path, timeout_s=120)
    assert path.read_bytes() == original
    failed = nbformat.read(tmp_path / "03_dies.failed.ipynb", as_version=4)
    assert [c for c in failed.cells if c.cell_type == "code"][0].outputs[0].text == "alive\n"


def test_main_exit_codes(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("RACECAR_PROFILE", "default")  # restored after the test
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    good = write_notebook(tmp_path / "01_good.ipynb",
                          "import os\nprint(os.environ['RACECAR_PROFILE'])")
    bad = write_notebook(tmp_path / "02_bad.ipynb", "1 / 0")
    third = write_notebook(tmp_path / "03_after.ipynb", "print('x')")
    third_bytes = third.read_bytes()

    assert main(["--profile", "smoke", str(good)]) == 0
    out = capsys.readouterr().out
    assert "[smoke] running 01_good.ipynb" in out and "all 1 notebook(s) done" in out
    code = [c for c in nbformat.read(good, as_version=4).cells if c.cell_type == "code"]
    assert code[0].outputs[0].text == "smoke\n"  # the profile reaches the kernel
    assert (tmp_path / "reports").is_dir()

    assert main(["--profile", "smoke", str(bad), str(third)]) == 1
    err = capsys.readouterr().err
    assert "FAILED 02_bad.ipynb" in err and "ZeroDivisionError" in err
    assert "02_bad.failed.ipynb" in err and (tmp_path / "02_bad.failed.ipynb").exists()
    assert third.read_bytes() == third_bytes  # the job stopped at the failure


def test_main_without_notebooks(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("RACECAR_PROFILE", "default")
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    monkeypatch.setattr(run_notebooks, "notebooks", lambda: [])
    assert main([]) == 0
    assert "no notebooks found" in capsys.readouterr().out

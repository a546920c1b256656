"""lib.study.report: figures as PNG + PDF, tables as Markdown + CSV, the number formatting."""
from __future__ import annotations

import csv

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lib.study import report  # noqa: E402
from lib.study.report import markdown_table, save_figure, save_table, show_table  # noqa: E402


def test_save_figure_writes_png_and_pdf_and_no_temporary_file(tmp_path):
    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot([0, 1, 2], [0, 1, 0])
    try:
        assert save_figure(fig, "curve", folder=tmp_path / "figs") is None
        out = tmp_path / "figs" / "curve.png"
    finally:
        plt.close(fig)
    folder = tmp_path / "figs"  # created on demand
    assert out == folder / "curve.png"
    assert sorted(p.name for p in folder.iterdir()) == ["curve.pdf", "curve.png"]
    assert (folder / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (folder / "curve.pdf").read_bytes()[:5] == b"%PDF-"


def test_save_figure_overwrites_in_place(tmp_path):
    for color in ("red", "blue"):
        fig, ax = plt.subplots(figsize=(1, 1))
        ax.plot([0, 1], color=color)
        save_figure(fig, "f", folder=tmp_path)
        plt.close(fig)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.pdf", "f.png"]


def test_save_figure_defaults_to_the_profiles_reports_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    monkeypatch.setenv("RACECAR_PROFILE", "smoke")
    fig = plt.figure(figsize=(1, 1))
    save_figure(fig, "x")
    assert (tmp_path / "reports" / "smoke" / "x.png").exists()
    assert (tmp_path / "reports" / "smoke" / "x.pdf").exists()
    assert not plt.fignum_exists(fig.number)      # closed: a notebook shows it once
    monkeypatch.setenv("RACECAR_PROFILE", "default")
    save_figure(plt.figure(figsize=(1, 1)), "x")
    assert (tmp_path / "reports" / "default" / "x.png").exists()


def test_show_table_prints_once_and_returns_nothing(capsys):
    assert show_table([{"a": 1, "b": "x|y"}]) is None
    assert markdown_table([{"a": None, "b": 2.5e-3}]).splitlines()[-1] == "|  | 2.500e-03 |"
    out = capsys.readouterr().out
    assert out.count("| a | b |") == 1 and "x\\|y" in out      # a | in a cell is escaped


def test_markdown_table_formats_floats():
    rows = [{"name": "a", "n": 3, "mse": 0.003157, "pct": 90.52, "big": 123456.0, "zero": 0.0,
             "flag": True},
            {"name": "b", "n": 10, "mse": 0.5, "pct": 100.0, "big": 12.3456789, "zero": -1e-4,
             "flag": False}]
    md = markdown_table(rows)
    assert md == ("| name | n | mse | pct | big | zero | flag |\n"
                  "|---|---|---|---|---|---|---|\n"
                  "| a | 3 | 3.157e-03 | 90.52 | 1.235e+05 | 0 | True |\n"
                  "| b | 10 | 0.5 | 100 | 12.35 | -1.000e-04 | False |\n")


def test_markdown_table_numpy_floats_like_python_floats():
    rows = [{"a": np.float32(0.003157), "b": np.float64(0.003157), "c": np.float32(2.5),
             "d": np.int64(7)}]
    assert markdown_table(rows).splitlines()[-1] == "| 3.157e-03 | 3.157e-03 | 2.5 | 7 |"


def test_markdown_table_columns_missing_values_and_empty():
    assert markdown_table([]) == "(no rows)\n"
    rows = [{"x": 1.0, "y": "u"}, {"x": 2.0}]
    # chosen columns, in the given order; missing cells are blank; extra keys dropped
    assert markdown_table(rows, ["y", "x"]) == "| y | x |\n|---|---|\n| u | 1 |\n|  | 2 |\n"
    assert markdown_table([{"v": float("nan")}]).splitlines()[-1] == "| nan |"


def test_save_table_writes_md_and_csv(tmp_path):
    rows = [{"model": "CNN", "mse_rad2": 0.003157, "n": 829},
            {"model": "CNN-LSTM", "mse_rad2": 0.001611, "n": 827, "extra": "dropped"}]
    md = save_table(rows, "table1", folder=tmp_path)
    assert md == markdown_table(rows, ["model", "mse_rad2", "n"])
    assert (tmp_path / "table1.md").read_text() == md
    assert "| CNN-LSTM | 1.611e-03 | 827 |" in md and "dropped" not in md
    with open(tmp_path / "table1.csv", newline="") as f:
        got = list(csv.reader(f))
    # the CSV keeps full precision
    assert got == [["model", "mse_rad2", "n"], ["CNN", "0.003157", "829"],
                   ["CNN-LSTM", "0.001611", "827"]]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table1.csv", "table1.md"]


def test_save_table_chosen_columns_and_empty_rows(tmp_path):
    rows = [{"a": 1, "b": 2.0, "c": "z"}]
    save_table(rows, "t", folder=tmp_path, columns=["c", "a"])
    assert (tmp_path / "t.md").read_text() == "| c | a |\n|---|---|\n| z | 1 |\n"
    assert (tmp_path / "t.csv").read_text().splitlines() == ["c,a", "z,1"]
    assert save_table([], "empty", folder=tmp_path) == "(no rows)\n"
    assert (tmp_path / "empty.md").read_text() == "(no rows)\n"
    assert (tmp_path / "empty.csv").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_write_index_lists_the_paper_set_and_the_rest(tmp_path):
    from lib.study.report import PAPER_SET, write_index

    fig = plt.figure()
    plt.plot([0, 1])
    save_figure(fig, "fig2_error", folder=tmp_path)
    save_figure(fig, "something_else", folder=tmp_path)
    plt.close(fig)
    save_table([{"a": 1}], "table1_real", folder=tmp_path)
    text = write_index(tmp_path).read_text()
    assert text.count("\n- **") == len(PAPER_SET) + 1
    assert "**fig2_error** — Fig. 2" in text and "[png](fig2_error.png)" in text
    assert "[md](table1_real.md)" in text and "[csv](table1_real.csv)" in text
    assert "**fig8_cnn_node_euler_sim**" in text and "missing" in text
    assert "**something_else** — something else: [pdf](something_else.pdf), [png](something_else.png)" in text


def test_log_line_names_files_relative_to_the_work_dir(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("RACECAR_WORKDIR", str(tmp_path))
    report.log_line(f"DAgger {tmp_path / 'runs' / 'default' / 'dagger'}: done; root {tmp_path}")
    assert capsys.readouterr().out == "DAgger runs/default/dagger: done; root .\n"
    report.log_line("/elsewhere/x.pt is not under it")
    assert capsys.readouterr().out == "/elsewhere/x.pt is not under it\n"

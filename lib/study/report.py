"""Saving figures and tables to ``reports/``: one helper for every notebook.

Figures go out as PNG and PDF, tables as Markdown and CSV; each file is written under a
temporary name and renamed when complete, so an interrupted run never leaves half a figure.
"""
from __future__ import annotations

import csv
import io
import sys
from pathlib import Path

import numpy as np

from lib import config
from lib.io import atomic_write


def save_figure(fig, name: str, folder: Path | None = None, dpi: int = 110,
                show: bool = True) -> None:
    """Write ``fig`` to ``reports/<profile>/<name>.png`` and ``.pdf``; show it where it is made.

    In a notebook (an IPython kernel) the figure is displayed inline once, then closed, so a
    pyplot figure is not shown a second time at the end of the cell; elsewhere nothing is shown.
    Returns nothing, so a cell that ends with it shows the figure and no file path.
    """
    folder = Path(folder or config.reports_dir())
    folder.mkdir(parents=True, exist_ok=True)
    for ext in ("png", "pdf"):
        buf = io.BytesIO()
        fig.savefig(buf, format=ext, dpi=dpi, bbox_inches="tight")
        atomic_write(folder / f"{name}.{ext}", buf.getvalue())
    if show and _in_notebook():
        from IPython.display import Image, display  # lazily: IPython only exists in a kernel

        display(Image(data=(folder / f"{name}.png").read_bytes(), format="png"))
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close(fig)


def _in_notebook() -> bool:
    """True inside a Jupyter kernel (not a plain python or pytest process)."""
    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None else None
    return shell is not None and type(shell).__name__ == "ZMQInteractiveShell"


def log_line(text: str) -> None:
    """Print one log line with the files under the work dir named relative to it (``runs/...``,
    ``data/...``): what a notebook shows names no machine's folders. Pass it as the ``log`` of
    lib functions that report progress (e.g. ``dagger.run_dagger(..., log=report.log_line)``)."""
    root = str(config.work_dir())
    print(str(text).replace(root.rstrip("/\\") + "/", "").replace(root, "."))


def _fmt(value) -> str:
    """One table cell: floats to 4 significant digits (or 3 in e-notation), None blank."""
    if value is None:
        return ""
    if isinstance(value, np.floating):  # np.float32 is not a float subclass
        value = float(value)
    if isinstance(value, float):
        if value != 0 and (abs(value) < 1e-2 or abs(value) >= 1e5):
            return f"{value:.3e}"
        return f"{value:.4g}"
    return str(value)


def markdown_table(rows: list[dict], columns: list[str] | None = None) -> str:
    """``rows`` (a list of dicts) as a GitHub Markdown table."""
    if not rows:
        return "(no rows)\n"
    columns = columns or list(rows[0])
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(row.get(c, "")).replace("|", "\\|") for c in columns)
                     + " |")
    return "\n".join(lines) + "\n"


def save_table(rows: list[dict], name: str, folder: Path | None = None,
               columns: list[str] | None = None) -> str:
    """Write ``rows`` to ``reports/<name>.md`` and ``.csv``; return the Markdown text."""
    folder = Path(folder or config.reports_dir())
    folder.mkdir(parents=True, exist_ok=True)
    columns = columns or (list(rows[0]) if rows else [])
    md = markdown_table(rows, columns)
    atomic_write(folder / f"{name}.md", md.encode())
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(folder / f"{name}.csv", buf.getvalue().encode())
    return md


def show_table(rows: list[dict], name: str | None = None, columns: list[str] | None = None) -> None:
    """Display ``rows`` as Markdown in a notebook, or print them elsewhere (and save them when
    ``name`` is given). Returns nothing, so a notebook shows the table once."""
    md = save_table(rows, name, columns=columns) if name else markdown_table(rows, columns)
    if _in_notebook():
        from IPython.display import Markdown, display  # lazily: IPython only exists in a kernel

        display(Markdown(md))
    else:
        print(md)


PAPER_SET = [
    ("fig1_track", "Fig. 1: the simulated `paper` track (the authors' indoor track's counterpart)", "01"),
    ("fig1_sim_vs_real", "Fig. 1: simulated camera frames beside the authors' real frames", "01"),
    ("fig2_error", "Fig. 2: the red-line detector's overlay and error e = 320 − cx", "01"),
    ("fig3_cnn_layers", "Fig. 3: the CNN's inference structure as a layer table (output shapes, parameters)", "02"),
    ("fig5_cnn_lstm_layers", "Fig. 5: the CNN-LSTM's inference structure as a layer table", "03"),
    ("fig5_cnn_node_layers_a", "Fig. 5: the CNN-NODE's inference structure, (a) the authors' stacked image", "04"),
    ("fig5_cnn_node_layers_b", "Fig. 5: the CNN-NODE's inference structure, (b) ODE-RNN over three frames", "04"),
    ("fig4_cnn_sim", "Fig. 4: CNN (ResNet-18) test predictions, simulated PD test run", "02"),
    ("fig4_cnn_real", "Fig. 4: CNN test predictions on the authors' real test folder", "02"),
    ("fig6_cnn_lstm_first_sim", "Fig. 6: CNN-LSTM model 1 (first data set), simulated test run", "03"),
    ("fig7_cnn_lstm_sim", "Fig. 7: CNN-LSTM model 2 (enriched data set), simulated test run", "03"),
    ("fig7_cnn_lstm_real", "Fig. 7: CNN-LSTM on the real test folder", "03"),
    ("fig8_cnn_node_euler_sim", "Fig. 8: CNN-NODE (Euler), simulated test run", "04"),
    ("fig8_cnn_node_euler_real", "Fig. 8: CNN-NODE (Euler) on the real test folder", "04"),
    ("fig9_cnn_node_rk4_sim", "Fig. 9: CNN-NODE (RK4), simulated test run", "04"),
    ("fig9_cnn_node_rk4_real", "Fig. 9: CNN-NODE (RK4) on the real test folder", "04"),
    ("table1_sim", "Table I on the simulated test run: every model and the reference points", "04"),
    ("table1_real", "Table I on the authors' real test folder, beside the paper's column", "04"),
    ("closed_loop_comparison", "Closed loop: PD, CNN, CNN-LSTM, CNN-NODE (RK4) by speed (table)", "04"),
    ("closed_loop_comparison_summary", "Closed loop: full runs and mean |CTE| per controller (figure)", "04"),
    ("closed_loop_comparison_runs", "Closed loop: every run of the comparison", "04"),
    ("mse_vs_closed_loop", "Offline MSE against closed-loop success and CTE", "04"),
    ("latency_export", "Real time: eager, TorchScript and ONNX ms per frame on 1 thread", "04"),
]
"""The paper's counterpart set in reports/: (name, one line, notebook)."""


def write_index(folder: Path | None = None) -> Path:
    """Write ``reports/README.md``: the paper's counterpart set, then every other figure and
    table found in the folder, one line each, with links; missing entries are marked."""
    folder = Path(folder or config.reports_dir())
    folder.mkdir(parents=True, exist_ok=True)
    have = {p.stem: sorted(q.suffix[1:] for q in folder.glob(p.stem + ".*"))
            for p in folder.iterdir() if p.suffix in (".png", ".md", ".csv", ".gif")
            and p.name != "README.md"}

    def line(name: str, text: str) -> str:
        links = ", ".join(f"[{ext}]({name}.{ext})" for ext in have.get(name, []))
        return f"- **{name}** — {text}: {links or '*missing (its notebook did not write it)*'}"

    known = {name for name, _, _ in PAPER_SET}
    lines = ["# reports/ — the figures and tables of the main job", "",
             "Written by the notebooks (`bash scripts/main.sh`); regenerate rather than edit.", "",
             "## The paper's counterpart set", ""]
    lines += [line(name, f"{text} (notebook {nb})") for name, text, nb in PAPER_SET]
    lines += ["", "## Every other figure and table", ""]
    lines += [line(name, name.replace("_", " ")) for name in sorted(have) if name not in known]
    path = folder / "README.md"
    atomic_write(path, ("\n".join(lines) + "\n").encode())
    return path

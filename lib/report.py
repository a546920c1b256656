"""Saving figures and tables to ``reports/``: one helper for every notebook.

Figures go out as PNG and PDF, tables as Markdown and CSV; each file is written under a
temporary name and renamed when complete, so an interrupted run never leaves half a figure.
"""
from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from lib.config import REPORTS_DIR
from lib.io import atomic_write


def save_figure(fig, name: str, folder: Path | None = None, dpi: int = 110) -> Path:
    """Write ``fig`` to ``reports/<name>.png`` and ``.pdf``; return the PNG path."""
    folder = Path(folder or REPORTS_DIR)
    folder.mkdir(parents=True, exist_ok=True)
    for ext in ("png", "pdf"):
        buf = io.BytesIO()
        fig.savefig(buf, format=ext, dpi=dpi, bbox_inches="tight")
        atomic_write(folder / f"{name}.{ext}", buf.getvalue())
    return folder / f"{name}.png"


def _fmt(value) -> str:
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
        lines.append("| " + " | ".join(_fmt(row.get(c, "")) for c in columns) + " |")
    return "\n".join(lines) + "\n"


def save_table(rows: list[dict], name: str, folder: Path | None = None,
               columns: list[str] | None = None) -> str:
    """Write ``rows`` to ``reports/<name>.md`` and ``.csv``; return the Markdown text."""
    folder = Path(folder or REPORTS_DIR)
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


def show_table(rows: list[dict], name: str | None = None, columns: list[str] | None = None):
    """Display ``rows`` as Markdown in a notebook (and save them when ``name`` is given)."""
    md = save_table(rows, name, columns=columns) if name else markdown_table(rows, columns)
    try:
        from IPython.display import Markdown, display
        display(Markdown(md))
    except ImportError:  # outside IPython
        print(md)
    return md

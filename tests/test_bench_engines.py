"""``python -m lib bench engines``: every model on every engine, outputs checked against eager."""
from __future__ import annotations

from lib.bench import engines
from lib.cli import main


def test_engines_bench_times_every_model_on_every_engine_and_agrees_with_eager(capsys):
    assert main(["bench", "engines", "--frames", "1"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| ") and "---" not in ln]
    header, rows = lines[0], [[c.strip() for c in ln.strip("|").split("|")] for ln in lines[1:]]
    assert "max abs diff vs eager" in header
    assert len(rows) == 3 * len(engines.ENGINES)               # two CNN sizes and the trunk
    for model, engine, ms, speedup, diff in rows:
        assert engine in engines.ENGINES and float(ms) > 0 and float(speedup) > 0
        assert float(diff) == 0.0 if engine == "eager" else float(diff) < 1e-4, (model, engine, diff)

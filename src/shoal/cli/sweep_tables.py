"""``shoal sweep --summary STORE --plain/--json``: a store's summary tables for scripts."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.console import Console

from shoal.cli.output import Column, OutputMode, TableData, emit


def _table(name: str, title: str, frame: Any, numeric: set[str]) -> TableData:
    cols = [Column(str(c), str(c), numeric=str(c) in numeric) for c in frame.columns]
    rows = [{str(k): v for k, v in rec.items()} for rec in frame.to_dict("records")]
    return TableData(name, title, cols, rows)


def emit_sweep_summary(console: Console, store: Path, mode: OutputMode) -> None:
    """Print the run status counts and per-metric statistics of ``store`` as ``--plain`` TSV or ``--json``."""
    from shoal.study.store import SweepStore
    from shoal.study.sweep import summary_tables

    st = SweepStore.open(store)
    groups, stats, status = summary_tables(st)
    m = st.manifest
    status_cols = {str(c) for c in status.columns if c not in groups}
    tables = [
        _table("status", "run status counts per group (one per run, case and scheme)", status, status_cols),
        _table(
            "statistics",
            "per metric and dof group (dofs: x, y or psi; in unit): team RMS over the agents and the group's dofs "
            "of each run, statistics over runs (worst = max)",
            stats,
            {"n", "nan", "mean", "std", "worst", "worst_run"},
        ),
    ]
    extra = {
        "store": str(store),
        "scenario": m["scenario"]["name"],
        "n_runs": m["n_runs"],
        "finished": len(st.finished_run_ids()),
        "monte_carlo": m.get("monte_carlo"),
        "grid": m.get("grid") or {},
    }
    emit(console, tables, mode, extra if mode == "json" else None)

"""``write_report``: the report of a run directory or of a sweep store, whichever the folder is."""

from __future__ import annotations

from pathlib import Path

from shoal.report.html import write_run_report
from shoal.report.sweep import write_sweep_report


def write_report(run_dir: Path | str, out: Path | None = None) -> Path:
    """Write ``DIR/report.html`` (or ``out``) for a ``shoal run`` directory or a sweep store; return its path."""
    root = Path(run_dir)
    if (root / "manifest.json").is_file() and not (root / "scenario.toml").is_file():
        return write_sweep_report(root, out)
    return write_run_report(root, out)

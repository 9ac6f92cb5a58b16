"""``write_report``: the report of a run directory or of a sweep store, whichever the folder is."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from shoal.report.html import start_run_report, write_run_report
from shoal.report.sweep import write_sweep_report


def write_report(run_dir: Path | str, out: Path | None = None) -> Path:
    """Write ``DIR/report.html`` (or ``out``) for a ``shoal run`` directory, a path-following run or a sweep store;
    return its path."""
    root = Path(run_dir)
    if (root / "manifest.json").is_file() and not (root / "scenario.toml").is_file():
        return write_sweep_report(root, out)
    from shoal.report.path_report import is_path_run_dir, write_path_report

    if is_path_run_dir(root):
        return write_path_report(root, out)
    return write_run_report(root, out)


def start_report(run_dir: Path | str, out: Path | None = None) -> Callable[[], Path]:
    """:func:`write_report` in two steps: read and render now, the returned call embeds ``figures/*.png`` and writes.

    A sweep store's report is written by the returned call in one go.
    """
    root = Path(run_dir)
    if (root / "manifest.json").is_file() and not (root / "scenario.toml").is_file():
        return lambda: write_sweep_report(root, out)
    from shoal.report.path_report import is_path_run_dir, write_path_report

    if is_path_run_dir(root):
        return lambda: write_path_report(root, out)
    return start_run_report(root, out)

"""``write_report``: the report of a run directory, a path-following run or a sweep store, whichever the folder is."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from shoal.report.html import start_run_report, write_run_report
from shoal.report.sweep import write_sweep_report


def _whole(root: Path) -> Callable[[Path, Path | None], Path] | None:
    """The writer of a folder whose report is written in one go (a sweep store, a path-following run), else None (a
    ``shoal run`` directory)."""
    if (root / "manifest.json").is_file() and not (root / "scenario.toml").is_file():
        return write_sweep_report
    from shoal.report.path_report import is_path_run_dir, write_path_report

    return write_path_report if is_path_run_dir(root) else None


def write_report(run_dir: Path | str, out: Path | None = None) -> Path:
    """Write ``DIR/report.html`` (or ``out``) for a ``shoal run`` directory, a path-following run or a sweep store;
    return its path."""
    root = Path(run_dir)
    whole = _whole(root)
    return whole(root, out) if whole is not None else write_run_report(root, out)


def start_report(run_dir: Path | str, out: Path | None = None) -> Callable[[], Path]:
    """:func:`write_report` in two steps: read and render now, the returned call embeds ``figures/*.png`` and writes.

    A sweep store's or a path-following run's report is written by the returned call in one go.
    """
    root = Path(run_dir)
    whole = _whole(root)
    if whole is not None:
        return lambda: whole(root, out)
    return start_run_report(root, out)

"""What every ``shoal`` command shares: the console, errors, exit codes, progress bars, output names."""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

EXIT_INPUT = 2
EXIT_DIVERGED = 3
EXIT_INTERRUPTED = 130


def console() -> Console:
    return Console(stderr=False, highlight=False)


def fail(message: str, code: int = EXIT_INPUT) -> typer.Exit:
    Console(stderr=True, highlight=False).print(f"[bold red]error:[/] {message}", soft_wrap=True)
    return typer.Exit(code)


def progress(console: Console, quiet: bool) -> Progress:
    """The progress bar of long commands: description, bar, count, elapsed and remaining time."""
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=quiet,
        transient=True,
    )


def default_out(name: str) -> Path:
    """``runs/<name>-<timestamp>`` with ``name`` made a safe file name, and not an existing directory."""
    from shoal.io.outputs import safe_name, unique_dir

    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return unique_dir(Path("runs") / f"{safe_name(name)}-{stamp}")


def fmt(x: float) -> str:
    if x != x:  # NaN
        return "—"
    if x == 0:
        return "0"
    if abs(x) < 1e-2 or abs(x) >= 1e4:
        return f"{x:.3e}"
    return f"{x:.4g}"

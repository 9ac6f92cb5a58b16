"""What every ``shoal`` command shares: the console, errors, exit codes, progress bars, output names.

Text that comes from the user or from files (messages, paths, names, table
cells, help strings) goes through rich, which reads ``[...]`` as markup and
drops it: ``[[faults]]``, ``[monte_carlo]`` or ``pinned = [...]`` would
vanish.  Every such text is passed through :func:`esc` (inside markup) or
printed as a :class:`rich.text.Text` (:func:`fail`); commands are added with
:func:`add_command`, which escapes their help.
"""

from __future__ import annotations

import datetime as _dt
import inspect
import os
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, get_type_hints

import typer
import typer.core
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.text import Text
from typer.models import ParameterInfo

EXIT_INPUT = 2
EXIT_DIVERGED = 3
EXIT_INTERRUPTED = 130

# Options that several commands declare alike: one definition each (help included).
FiguresOption = Annotated[bool, typer.Option("--figures/--no-figures", help="Write figures/*.png")]
ReportOption = Annotated[bool, typer.Option("--report/--no-report", help="Write report.html (self-contained, offline)")]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar")]
ForceOption = Annotated[
    bool, typer.Option("--force", help="Replace the results already in --out (only shoal's own files are removed)")
]
SummaryPlainOption = Annotated[bool, typer.Option("--plain", help="Summary as tab-separated text for scripts (no progress bar)")]
SummaryJsonOption = Annotated[bool, typer.Option("--json", help="Summary as one JSON object on stdout (no progress bar)")]
#: The scenario of ``shoal run`` and ``shoal fleet``.
ScenarioArgument = Annotated[str, typer.Argument(help="A scenario .toml file or a bundled name such as thesis/3.7.2")]
#: The run directory of ``shoal run`` and ``shoal fleet`` (None: :func:`default_out`).
RunOutOption = Annotated[Path | None, typer.Option("--out", "-o", help="Output directory (default runs/<name>-<timestamp>)")]
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set", "-s", metavar="KEY=VALUE", help="Set a dotted scenario key to a TOML value, as sweep --grid; repeatable"
    ),
]


def console() -> Console:
    """The standard-output console of the commands (markup on: data goes through :func:`esc`)."""
    return Console(stderr=False, highlight=False)


def esc(value: object) -> str:
    """``str(value)`` with rich markup escaped, for interpolation into markup strings and table cells."""
    return escape(str(value))


def fail(message: str, code: int = EXIT_INPUT) -> typer.Exit:
    """Print ``error: message`` (literally, brackets kept) to standard error; return the Exit to raise."""
    Console(stderr=True, highlight=False).print(Text("error: ", style="bold red") + Text(message), soft_wrap=True)
    return typer.Exit(code)


def os_error_reason(exc: OSError) -> str:
    """The reason of an OSError in words (``Permission denied``), without the errno."""
    return exc.strerror or str(exc) or type(exc).__name__


def writable_dir(path: Path, option: str = "--out") -> Path:
    """Create ``path`` (with parents) if needed and check that files can be written in it.

    Raises the :func:`fail` exit (code 2) with one line naming the directory,
    the reason and the option to change.
    """
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        reason = "it exists and is not a directory"
    except OSError as exc:
        reason = os_error_reason(exc)
    else:
        if not path.is_dir():  # pragma: no cover - mkdir raised for a file
            reason = "it is not a directory"
        elif not os.access(path, os.W_OK | os.X_OK):
            reason = "permission denied"
        else:
            return path
    raise fail(f"cannot write the output directory {path}: {reason}; give {option} a directory you can write")


def write_failed(exc: OSError, what: str = "the outputs") -> typer.Exit:
    """The :func:`fail` exit for an OSError met while writing ``what``."""
    where = f" {exc.filename}" if exc.filename else ""
    return fail(f"cannot write {what}{where}: {os_error_reason(exc)}; check the disk space and permissions of --out")


def add_command(app: typer.Typer, name: str, command: Callable[..., Any]) -> None:
    """Register ``command`` as ``shoal NAME`` with its help shown literally.

    typer renders help through rich markup, which would drop ``[monte_carlo]``
    from "the scenario's [monte_carlo] section"; the docstring and every
    parameter's help are escaped here.  The (string) annotations are resolved
    once and stored back on ``command``, so typer reads the escaped
    :class:`typer.models.ParameterInfo` objects instead of evaluating new ones.
    """
    rich_help = bool(getattr(typer.core, "HAS_RICH", True))  # TYPER_USE_RICH=0: plain click help, nothing to escape
    if rich_help and not getattr(command, "_shoal_help_escaped", False):
        hints = get_type_hints(command, include_extras=True)
        infos = [info for hint in hints.values() for info in getattr(hint, "__metadata__", ())]
        infos += [p.default for p in inspect.signature(command).parameters.values()]  # `x: int = typer.Option(...)`
        for info in infos:
            if isinstance(info, ParameterInfo) and info.help and not getattr(info, "_shoal_help_escaped", False):
                info.help = escape(info.help)
                info._shoal_help_escaped = True  # type: ignore[attr-defined]  # shared options: escape once
        command.__annotations__ = hints
        command._shoal_help_escaped = True  # type: ignore[attr-defined]
    doc = inspect.getdoc(command)
    app.command(name, help=(escape(doc) if rich_help else doc) if doc else None)(command)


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

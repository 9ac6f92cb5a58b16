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
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, get_type_hints

import typer
import typer.core
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.text import Text
from typer.models import ParameterInfo

if TYPE_CHECKING:  # pragma: no cover
    from shoal.io.outputs import OutputLock

EXIT_INPUT = 2
EXIT_DIVERGED = 3
EXIT_INTERRUPTED = 130

# Options that several commands declare alike: one definition each (help included).
FiguresOption = Annotated[bool, typer.Option("--figures/--no-figures", help="Write figures/*.png")]
ReportOption = Annotated[bool, typer.Option("--report/--no-report", help="Write report.html (self-contained, offline)")]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar and no notes")]
ForceOption = Annotated[
    bool, typer.Option("--force", help="Replace the results already in --out (only shoal's own files are removed)")
]
SummaryPlainOption = Annotated[bool, typer.Option("--plain", help="Summary as tab-separated text for scripts (no progress bar)")]
SummaryJsonOption = Annotated[bool, typer.Option("--json", help="Summary as one JSON object on stdout (no progress bar)")]
#: The scenario of ``shoal run`` and ``shoal fleet``.
ScenarioArgument = Annotated[str, typer.Argument(help="A scenario .toml file or a bundled name such as thesis/3.7.2")]


#: The run directory of ``shoal run`` and ``shoal fleet`` (None: :func:`default_out`).
def out_path(value: str) -> Path:
    """The ``--out`` directory given on the command line; an empty one (``--out ''``) is refused (exit 2).

    An empty path would be the current directory, where results would mix with
    whatever is there; ``--out .`` says so explicitly.
    """
    if not value.strip():
        raise fail("--out is empty; give a directory (--out . for the current one)")
    return Path(value)


RunOutOption = Annotated[
    Path | None,
    typer.Option("--out", "-o", parser=out_path, help="Output directory (default runs/<name>-<timestamp>)"),
]
#: Print every FDI detection of ``shoal run`` (default: one summary line).
VerboseOption = Annotated[bool, typer.Option("--verbose", "-v", help="Print every FDI detection as the runs finish")]
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set", "-s", metavar="KEY=VALUE", help="Set a dotted scenario key to a TOML value, as sweep --grid; repeatable"
    ),
]


#: Width of the standard-output console when it is not a terminal (a pipe or a file): tables are never cut at 80.
PIPE_WIDTH = 1000


class StdoutConsole(Console):
    """A console on standard output that ends the command quietly (exit 0) when the reader goes (``| head``)."""

    def on_broken_pipe(self) -> None:
        """Send the rest of the output to the null device and exit 0 (rich's own exits 1)."""
        silence_stdout()
        raise SystemExit(0)


def silence_stdout() -> None:
    """Point standard output at the null device (after a broken pipe), so that nothing more fails on it."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # pragma: no cover - no file descriptor (captured in tests)
        pass


def write_stdout(con: Console, text: str) -> None:
    """Write ``text`` as it is to the console's file; a reader that went away (``| head``) ends the command with exit 0."""
    try:
        con.file.write(text)
        con.file.flush()
    except BrokenPipeError:
        silence_stdout()
        raise SystemExit(0) from None


def console() -> Console:
    """The standard-output console of the commands (markup on: data goes through :func:`esc`).

    Where standard output is not a terminal (and ``COLUMNS`` is not set), it is
    :data:`PIPE_WIDTH` wide, so a table piped into a file or another program
    keeps every column whole.
    """
    return stdout_console(highlight=False)


def stdout_console(**kwargs: Any) -> Console:
    """A :class:`StdoutConsole` with ``kwargs``; :data:`PIPE_WIDTH` wide when standard output is not a terminal."""
    con = StdoutConsole(stderr=False, **kwargs)
    if "width" not in kwargs and not con.is_terminal and not os.environ.get("COLUMNS"):
        con.width = PIPE_WIDTH
    return con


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


def install_hint(extra: str) -> str:
    """The install command of ``extra`` as the README gives it, and the pip one."""
    return f".venv/bin/python tools/install.py {extra} (or pip install 'shoal[{extra}]')"


def require_extra(extra: str, modules: tuple[str, ...], what: str) -> None:
    """Refuse (exit 2) before any work when a module of ``extra`` is missing; ``what`` is the option needing it."""
    import importlib.util

    missing = []
    for m in modules:
        try:
            found = importlib.util.find_spec(m) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            missing.append(m)
    if missing:
        raise fail(f"{what} needs the {extra} extra ({', '.join(missing)} missing); install it with {install_hint(extra)}")


def claim_out(out_dir: Path, force: bool, option: str = "--out") -> OutputLock:
    """Lock and prepare ``out_dir`` (:func:`shoal.io.outputs.claim_output_dir`): ``with claim_out(...):``.

    An unusable or busy directory is the :func:`fail` exit (code 2); the lock
    is released when the ``with`` block ends.
    """
    from shoal.io.outputs import OutputDirError, claim_output_dir

    try:
        return claim_output_dir(out_dir, force=force, option=option)
    except OutputDirError as exc:
        raise fail(str(exc)) from None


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

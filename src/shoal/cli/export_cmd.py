"""``shoal export NAME``: copy a bundled scenario out as a file that ``shoal run FILE`` runs."""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Annotated

import typer

from shoal.cli.common import add_command, console, esc, fail, os_error_reason


def suggestion(name: str, names: list[str]) -> str:
    """`` (did you mean thesis/3.7.2?)``-style hint for a mistyped bundled name, or ``""``.

    >>> suggestion("thesis/3.72", ["thesis/3.7.1", "thesis/3.7.2", "env/current"])
    ' (did you mean thesis/3.7.2 or thesis/3.7.1?)'
    >>> suggestion("thesis/3.72", ["thesis/3.7.1", "thesis/3.7.2", "thesis/4.3.2"])
    ' (did you mean thesis/3.7.2, thesis/4.3.2 or thesis/3.7.1?)'
    >>> suggestion("nothing-like-it", ["env/current"])
    ''
    """
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.6)
    if not close:
        return ""
    return f" (did you mean {', '.join(close[:-1]) + ' or ' if len(close) > 1 else ''}{close[-1]}?)"


def exported_text(name: str) -> str:
    """The text of bundled scenario ``name`` as a standalone file (:func:`standalone_text`)."""
    from importlib import resources

    from shoal.scenarios.loader import BUNDLED_PACKAGE

    group, _, base = name.partition("/")
    return standalone_text(resources.files(BUNDLED_PACKAGE).joinpath(group, f"{base}.toml").read_text(encoding="utf-8"), name)


def standalone_text(text: str, name: str) -> str:
    """A scenario's text that runs on its own: as given without ``include``, else with the includes merged in.

    A scenario without ``include`` is copied as shipped (its comments kept); one
    with includes is written with them merged in (the bundled overlays are not
    beside the exported file), under a comment that says so.
    """
    from shoal.scenarios.loader import INCLUDE_KEY, parse_toml, resolve_includes

    raw = parse_toml(text, name)
    if INCLUDE_KEY not in raw:
        return text
    import tomli_w

    merged = resolve_includes(raw, name)
    refs = raw[INCLUDE_KEY] if isinstance(raw[INCLUDE_KEY], list) else [raw[INCLUDE_KEY]]
    head = f"# The bundled scenario {name}, exported by `shoal export` with its includes ({', '.join(refs)}) merged in.\n"
    return head + tomli_w.dumps(merged)


def default_path(name: str) -> Path:
    """``thesis/3.7.2`` -> ``thesis-3.7.2.toml`` (in the current directory)."""
    return Path(name.replace("/", "-") + ".toml")


def export_cmd(
    name: Annotated[str, typer.Argument(help="A bundled scenario name (see `shoal list`), e.g. thesis/3.7.2")],
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="File to write (default: NAME with / as -, thesis-3.7.2.toml; -: stdout)")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing file")] = False,
) -> None:
    """Copy a bundled scenario out as a .toml file to edit and run with `shoal run FILE`."""
    from shoal.scenarios.loader import bundled_names

    names = bundled_names()
    if name not in names:
        raise fail(f"unknown bundled scenario {name!r}{suggestion(name, names)}; `shoal list` shows them all")
    text = exported_text(name)
    if out is not None and str(out) == "-":
        typer.echo(text, nl=False)
        return
    path = out if out is not None else default_path(name)
    if path.exists() and not force:
        raise fail(f"{path} exists; give another --out, or --force to replace it")
    if path.is_dir():
        raise fail(f"{path} is a directory; give --out a file name, e.g. {path / default_path(name)}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise fail(f"cannot write {path}: {os_error_reason(exc)}; give another --out") from None
    console().print(f"wrote {esc(path)}: edit it, then run it with `shoal run {esc(path)}`")


def register(app: typer.Typer) -> None:
    """Add ``shoal export`` to ``app``."""
    add_command(app, "export", export_cmd)

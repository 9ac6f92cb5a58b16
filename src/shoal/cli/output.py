"""Tables of the command line, for people (rich), for scripts (``--plain``, ``--json``).

A command builds :class:`TableData` (column keys, headers with units, rows
of raw values) once and :func:`emit` renders it:

* rich (default): boxed tables; names and numbers never wrap or get cut
  (the columns of free text, such as descriptions, fold to make room, and
  a table that still does not fit runs past the terminal's width rather
  than lose characters), headers wrap at spaces; cell text is never read as markup, so ``[[faults]]``
  stays as written;
* ``--plain``: per table a ``# title`` line, then tab-separated header and
  rows, numbers in full precision (``nan`` where undefined);
* ``--json``: one JSON object on stdout, ``{..., "tables": {name: {"title",
  "columns": [{"key", "header", "unit"}], "rows": [{key: value}]}}}``, NaN
  as ``null``; the rows carry every field (ids as well as the labels shown).

Columns with no value in any row (``None`` or ``""``) are dropped in every
mode; NaN is a value ("undefined", shown as ``—``) and keeps its column.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from rich.console import Console
from rich.table import Table
from rich.text import Text

from shoal.cli.common import fmt, write_stdout

OutputMode = Literal["rich", "plain", "json"]


@dataclass(frozen=True)
class Column:
    """One column: the row key, its header (with the unit), and how it is shown."""

    key: str
    header: str
    unit: str = ""
    numeric: bool = False
    fold: bool = False  # long free text (descriptions): fold onto several lines


@dataclass
class TableData:
    """A table to show: ``name`` keys it in the JSON output."""

    name: str
    title: str
    columns: list[Column]
    rows: list[dict[str, Any]]
    caption: str = ""
    styles: dict[tuple[int, str], str] = field(default_factory=dict)  # (row index, key) -> rich style


def output_mode(plain: bool, as_json: bool) -> OutputMode:
    """The mode of ``--plain`` / ``--json`` (both: ValueError)."""
    if plain and as_json:
        raise ValueError("give --plain or --json, not both")
    return "json" if as_json else "plain" if plain else "rich"


def _empty(v: Any) -> bool:
    return v is None or v == ""  # NaN is a value: the metric is undefined (an error that never settles)


def without_empty_columns(table: TableData) -> TableData:
    """``table`` without the columns in which no row has a value."""
    keep = [c for c in table.columns if any(not _empty(r.get(c.key)) for r in table.rows)]
    if not table.rows:
        keep = list(table.columns)
    return TableData(table.name, table.title, keep, table.rows, table.caption, table.styles)


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return fmt(v)
    if v is None:
        return "—"
    return str(v)


#: Narrowest a folding (free-text) column gets before the table grows past the terminal.
FOLD_MIN_WIDTH = 12


def to_rich(table: TableData, max_width: int = 80) -> tuple[Table, int]:
    """The rich rendering of ``table`` and the width it needs (see the module docstring).

    Every name and number column is as wide as its header when the table
    then fits in ``max_width``, else as its widest cell (or header word, the
    header wrapping); only the free-text columns shrink, down to
    :data:`FOLD_MIN_WIDTH`.
    """
    t = Table(title=Text(table.title), caption=Text(table.caption) if table.caption else None)
    cells = [[_cell(r.get(c.key)) for c in table.columns] for r in table.rows]
    least: list[int] = []
    natural: list[int] = []
    for j, c in enumerate(table.columns):
        if c.fold:
            least.append(FOLD_MIN_WIDTH)
            natural.append(FOLD_MIN_WIDTH)
            continue
        widest_cell = max((len(row[j]) for row in cells), default=0)
        least.append(max([widest_cell, *(len(w) for w in c.header.split())]))
        natural.append(max(widest_cell, len(c.header)))
    frame = 3 * len(table.columns) + 1  # padding and vertical borders
    widths = natural if sum(natural) + frame <= max_width else least
    for c, width in zip(table.columns, widths, strict=True):
        if c.fold:
            t.add_column(Text(c.header), overflow="fold", min_width=FOLD_MIN_WIDTH)
        else:
            t.add_column(Text(c.header), justify="right" if c.numeric else "left", width=width, overflow="fold")
    for i, row in enumerate(cells):
        t.add_row(
            *[
                Text(v, style=table.styles.get((i, c.key), ""), no_wrap=not c.fold)
                for v, c in zip(row, table.columns, strict=True)
            ]
        )
    return t, sum(widths) + frame


def _plain_value(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    if v is None:
        return ""
    return str(v).replace("\t", " ").replace("\n", " ")


def to_plain(table: TableData) -> str:
    """Tab-separated text of ``table`` after a ``# title`` line."""
    lines = [f"# {table.title}", "\t".join(c.header for c in table.columns)]
    lines += ["\t".join(_plain_value(r.get(c.key)) for c in table.columns) for r in table.rows]
    return "\n".join(lines)


def json_value(v: Any) -> Any:
    """``v`` as a JSON-ready value: NaN and infinities as ``None``, numpy scalars as Python numbers."""
    if hasattr(v, "item") and not isinstance(v, (str, bytes)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (list, tuple)):
        return [json_value(x) for x in v]
    if isinstance(v, dict):
        return {str(k): json_value(x) for k, x in v.items()}
    return v


def to_json(table: TableData) -> dict[str, Any]:
    """The JSON object of ``table``."""
    return {
        "title": table.title,
        "columns": [{"key": c.key, "header": c.header, "unit": c.unit} for c in table.columns],
        "rows": [json_value(dict(r)) for r in table.rows],
    }


def emit(console: Console, tables: Sequence[TableData], mode: OutputMode, extra: dict[str, Any] | None = None) -> None:
    """Show ``tables`` in ``mode``; ``extra`` (JSON mode only) are further top-level keys of the object."""
    shown = [without_empty_columns(t) for t in tables]
    if mode == "json":
        obj = {**json_value(extra or {}), "tables": {t.name: to_json(t) for t in shown}}
        write_stdout(console, json.dumps(obj, indent=1, ensure_ascii=False) + "\n")
    elif mode == "plain":
        write_stdout(console, "\n\n".join(to_plain(t) for t in shown) + "\n")
    else:
        for t in shown:
            rich_table, needed = to_rich(t, console.width)
            if needed <= console.width:
                console.print(rich_table)
            else:  # wider than the terminal: let the lines run on rather than cut a name or a number
                wide = type(console)(
                    file=console.file,
                    width=needed,
                    highlight=False,
                    force_terminal=console.is_terminal,
                    color_system=console.color_system,  # type: ignore[arg-type]
                )
                wide.print(rich_table, crop=False)

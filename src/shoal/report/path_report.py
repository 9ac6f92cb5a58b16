"""The report of a path-following run directory (``shoal report RUN_DIR`` of ``shoal path-follow``'s output).

One self-contained, offline page from the files the run wrote: what the run was (``summary.json``
and the attributes of ``timeseries.nc``), the per-vehicle and fleet metrics of ``metrics.csv`` as
sortable tables, and the figures of ``figures/`` embedded (3-D paths and projections, depth and
attitude, fin and propeller commands with their saturation, coordination, and the navigation
errors of a fleet on its own sensors).  It reads files only: nothing is run again.
"""

from __future__ import annotations

import csv
import json
from html import escape
from pathlib import Path
from typing import Any

from shoal.errors import ShoalError
from shoal.io import netcdf3
from shoal.io.atomic import atomic_write_text
from shoal.report.html import _img, _kv_table, _page, sortable_table

__all__ = ["is_path_run_dir", "render_path_report", "write_path_report"]

#: The figures of a path-following run, in the order the page shows them.
FIGURES = ("paths", "depth_attitude", "actuators", "coordination", "navigation")


def is_path_run_dir(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds the ``timeseries.nc`` of a path-following run."""
    f = Path(run_dir) / "timeseries.nc"
    if not f.is_file() or (Path(run_dir) / "scenario.toml").is_file():  # shoal run's formation runs write it
        return False
    try:
        return netcdf3.read(f).attrs.get("kind") == "path_following"
    except (OSError, ValueError):
        return False


def _metric_tables(rows: list[dict[str, str]]) -> str:
    """One table of every vehicle's metrics (a column per metric and dof) and one of the fleet's."""
    parts = []
    for title, keep in (("Per vehicle", lambda a: a not in ("fleet", "surface")), ("Fleet", lambda a: a in ("fleet", "surface"))):
        mine = [r for r in rows if keep(r["agent"])]
        if not mine:
            continue
        cols = list(dict.fromkeys((r["metric"], r["dof"], r["unit"]) for r in mine))
        agents = list(dict.fromkeys(r["agent"] for r in mine))
        value = {(r["agent"], r["metric"], r["dof"]): float(r["value"]) for r in mine}
        headers = ["agent", *[f"{m} ({d}; {u})" for m, d, u in cols]]
        body = [[a, *[value.get((a, m, d), "") for m, d, _ in cols]] for a in agents]
        parts.append(f"<h2>{escape(title)}</h2>" + sortable_table(headers, body, numeric=[False] + [True] * len(cols)))
    return "".join(parts)


def render_path_report(run_dir: Path) -> str:
    """The HTML of the report of the path-following run in ``run_dir``."""
    root = Path(run_dir)
    try:
        summary = json.loads((root / "summary.json").read_text(encoding="utf-8"))
        with (root / "metrics.csv").open(encoding="utf-8", newline="") as fh:
            rows = list(csv.DictReader(fh))
        attrs = netcdf3.read(root / "timeseries.nc").attrs
    except (OSError, ValueError, KeyError) as exc:
        raise ShoalError(f"{root}: cannot read the path-following run ({exc}); run `shoal path-follow` again") from None
    name = str(summary.get("scenario", attrs.get("scenario", root.name)))
    isolated = summary.get("isolated") or {}
    faults = ", ".join(f"vehicle {k}: {v['actuator']} at {v['t']:.1f} s" for k, v in isolated.items())
    facts: list[tuple[str, Any]] = [
        ("scenario", f"{name} ({attrs.get('source', '')})"),
        ("scheme", summary.get("scheme", "")),
        ("vehicles", summary.get("vehicles", "")),
        ("simulated", f"{summary.get('t_final', 0.0):g} s, {summary.get('steps', '')} steps"),
        ("in the formation at the end", ", ".join(str(v) for v in summary.get("in_formation_at_end", []))),
        ("isolated faults", faults or "none"),
        ("network", ", ".join(f"{k} {v:g}" for k, v in (summary.get("network") or {}).items()) or "ideal"),
    ]
    nav = summary.get("navigation")
    if nav:
        alarms = ", ".join(f"vehicle {k}: {s} at {t:.1f} s" for k, d in nav["sensor_alarms"].items() for s, t in d.items())
        facts += [("navigation error (fleet rms)", f"{nav['position_estimation_rms']:.3g} m"),
                  ("sensor alarms", alarms or "none")]  # fmt: skip
    body = [f"<h1>Path following: {escape(name)}</h1>", _kv_table(facts), _metric_tables(rows), "<h2>Figures</h2>"]
    drawn = [n for n in FIGURES if (root / "figures" / f"{n}.png").is_file()]
    body += [_img(n, (root / "figures" / f"{n}.png").read_bytes()) for n in drawn]
    if not drawn:
        body.append("<p class='muted'>No figures: the run was written with --no-figures.</p>")
    return _page(f"shoal report: {name}", "".join(body))


def write_path_report(run_dir: Path, out: Path | None = None) -> Path:
    """Write ``RUN_DIR/report.html`` (or ``out``) for a path-following run; return its path."""
    path = Path(out) if out is not None else Path(run_dir) / "report.html"
    atomic_write_text(path, render_path_report(Path(run_dir)))
    return path

"""Report of a sweep: distributions of each metric and the worst cases.

The core, :func:`render_sweep_report`, takes a pandas DataFrame of long-format
metrics (``case, scheme, agent, dof, metric, value``, the ``metrics.csv``
layout) with any number of extra parameter columns (one per swept key, plus
``run_id`` / ``seed`` if present) and, optionally, a runs DataFrame
(``case, scheme, status, t_diverged, ...`` plus the same parameter columns).
:func:`write_sweep_report` reads a sweep store directory (``manifest.json``,
``results/*.parquet``, ``runs/*.parquet``, see :mod:`shoal.study.store`) into
those frames.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from html import escape
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shoal.errors import ShoalError
from shoal.plots.figures import SCHEME_COLOURS, SCHEME_LABELS
from shoal.report.html import METRIC_ORDER, PLOTLY_CONFIG, _atomic_write, _page, sortable_table

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

LONG_COLUMNS = ("case", "scheme", "agent", "dof", "metric", "value")
_NOT_PARAMS = {*LONG_COLUMNS, "label", "status", "t_diverged", "message", "wall_s"}


def parameter_columns(df: pd.DataFrame) -> list[str]:
    """The extra (parameter) columns of a long-format metrics frame, in order."""
    return [c for c in df.columns if c not in _NOT_PARAMS]


def team_values(df: pd.DataFrame) -> pd.DataFrame:
    """One value per sweep point, case, scheme and metric: RMS over agents and dofs (NaN left out)."""
    import pandas as pd

    keys = [*parameter_columns(df), "case", "scheme", "metric"]
    per = df[df["agent"].astype(str) != "team"].copy()
    per["sq"] = per["value"].astype(float) ** 2
    g = per.groupby(keys, dropna=False, sort=False)["sq"]
    out = g.mean().pow(0.5).rename("value").reset_index()
    return pd.DataFrame(out)


def _box_figure(team: pd.DataFrame, metric: str) -> Any:
    import plotly.graph_objects as go

    fig = go.Figure()
    sub = team[team["metric"] == metric]
    params = [c for c in parameter_columns(team) if c != "value"]
    for scheme in dict.fromkeys(sub["scheme"]):
        s = sub[sub["scheme"] == scheme]
        text = [
            ", ".join(f"{p} = {row[p]}" for p in params) + (f", case {row['case']}" if row["case"] else "")
            for _, row in s.iterrows()
        ]
        fig.add_trace(
            go.Box(
                y=s["value"].astype(float).tolist(),
                name=SCHEME_LABELS.get(str(scheme), str(scheme)),
                marker_color=SCHEME_COLOURS.get(str(scheme)),
                boxpoints="all",
                jitter=0.4,
                pointpos=0,
                text=text,
                hovertemplate="%{y:.4g}<br>%{text}<extra></extra>",
            )
        )
    fig.update_layout(
        title={"text": f"{metric}: team RMS over agents and dofs, distribution over the sweep", "x": 0.5},
        yaxis_title=metric,
        height=420,
        template="plotly_white",
        showlegend=False,
        margin={"l": 70, "r": 20, "t": 60, "b": 60},
    )
    return fig


def render_sweep_report(
    metrics: pd.DataFrame,
    runs: pd.DataFrame | None = None,
    title: str = "sweep",
    worst: int = 10,
    manifest: dict[str, Any] | None = None,
) -> str:
    """HTML of a sweep report from long-format metrics with parameter columns.

    Per metric: a box plot of the team value (RMS over agents and dofs) per scheme
    across the sweep points (hover a point for its parameters), and a sortable
    table of the ``worst`` sweep points (largest value).  Runs that did not finish
    (``runs.status != "ok"``) are listed first.
    """
    missing = [c for c in LONG_COLUMNS if c not in metrics.columns]
    if missing:
        raise ShoalError(f"sweep metrics need the columns {', '.join(LONG_COLUMNS)}; missing {', '.join(missing)}")
    metrics = metrics.copy()
    metrics["case"] = metrics["case"].fillna("").astype(str)
    params = parameter_columns(metrics)
    parts = [f"<h1>Sweep report: {escape(title)}</h1>"]
    if manifest:
        scen = manifest.get("scenario", {})
        name = scen.get("name", "") if isinstance(scen, dict) else str(scen)
        parts.append(f"<p class='small muted'>scenario {escape(str(name))} · parameters: {escape(', '.join(params) or '—')}</p>")
    if runs is not None and len(runs):
        bad = runs[runs["status"].astype(str) != "ok"]
        parts.append(f"<h2>Run status</h2><p>{len(runs) - len(bad)} of {len(runs)} runs finished.</p>")
        if len(bad):
            cols = [
                c for c in (*parameter_columns(runs), "case", "scheme", "status", "t_diverged", "message") if c in bad.columns
            ]
            parts.append("<div class='alert' id='diverged-alert'><b>Runs that did not finish</b></div>")
            parts.append(
                sortable_table(
                    cols,
                    bad[cols].astype(object).where(bad[cols].notna(), "").values.tolist(),
                    numeric=[c in ("t_diverged",) for c in cols],
                    row_classes=["diverged"] * len(bad),
                )
            )
    team = team_values(metrics)
    present = [m for m in METRIC_ORDER if m in set(team["metric"])] + sorted(set(team["metric"]) - set(METRIC_ORDER))
    for k, metric in enumerate(present):
        parts.append(f"<h2>{escape(metric)}</h2>")
        fig = _box_figure(team, metric)
        parts.append(fig.to_html(full_html=False, include_plotlyjs=False, div_id=f"sweep-{k}", config=PLOTLY_CONFIG))
        sub = team[team["metric"] == metric].copy()
        sub = sub[np.isfinite(sub["value"].astype(float))].sort_values("value", ascending=False).head(worst)
        cols = [*params, "case", "scheme", "value"]
        parts.append(f"<h4>Worst {len(sub)} (largest team value)</h4>")
        parts.append(
            sortable_table(
                cols, sub[cols].values.tolist(), numeric=[c == "value" or _is_num(sub[c]) for c in cols], table_id=f"worst-{k}"
            )
        )
        desc = team[team["metric"] == metric].groupby("scheme", sort=False)["value"].describe()
        rows = [[s, *desc.loc[s].tolist()] for s in desc.index]
        parts.append(sortable_table(("scheme", *desc.columns), rows, numeric=(False, *([True] * len(desc.columns)))))
    return _page(f"shoal sweep report: {title}", "".join(parts))


def _is_num(col: Any) -> bool:
    import pandas as pd

    return bool(pd.api.types.is_numeric_dtype(col))


def read_sweep_store(root: Path) -> tuple[pd.DataFrame, pd.DataFrame | None, dict[str, Any]]:
    """(metrics, runs, manifest) of a sweep store directory."""

    manifest = json.loads((root / "manifest.json").read_text(encoding="utf-8"))
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise ShoalError("reading a sweep store needs pyarrow; install it with `pip install pyarrow`") from None

    from shoal.study.store import SweepStore

    store = SweepStore.open(root)  # reads only committed chunks (a half-written one is ignored)
    metrics = store.results()
    if metrics.empty:
        raise ShoalError(f"{root}: the sweep store has no results yet (results/part-*.parquet)")
    runs = store.runs()
    return metrics, (runs if not runs.empty else None), manifest


def write_sweep_report(root: Path, out: Path | None = None, drop: Sequence[str] = ("run_id", "seed")) -> Path:
    """Write ``ROOT/report.html`` for a sweep store directory; return its path."""
    metrics, runs, manifest = read_sweep_store(root)
    metrics = metrics.drop(columns=[c for c in drop if c in metrics.columns and metrics[c].nunique() <= 1])
    scen = manifest.get("scenario", {})
    title = str(scen.get("name", root.name)) if isinstance(scen, dict) else root.name
    path = out if out is not None else root / "report.html"
    _atomic_write(path, render_sweep_report(metrics, runs, title, manifest=manifest))
    return path

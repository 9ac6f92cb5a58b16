"""Report of a sweep: distributions of each metric and the worst cases.

The core, :func:`render_sweep_report`, takes a pandas DataFrame of long-format
metrics (``case, scheme, agent, dof, metric, value``, the ``metrics.csv``
layout) with any number of extra parameter columns (one per swept key, plus
``run_id`` / ``seed`` if present) and, optionally, a runs DataFrame
(``case, scheme, status, t_diverged, ...`` plus the same parameter columns).
:func:`write_sweep_report` reads a sweep store directory (``manifest.json``,
``results/*.parquet``, ``runs/*.parquet``, see :mod:`shoal.io.store`) into
those frames.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from html import escape
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from shoal.errors import ShoalError
from shoal.plots.figures import SCHEME_COLOURS, SCHEME_LABELS
from shoal.report.html import METRIC_ORDER, PLOTLY_CONFIG, _atomic_write, _page, sortable_table
from shoal.scenarios.schema import PER_RUN_SEED_KEYS

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

LONG_COLUMNS = ("case", "scheme", "agent", "dof", "metric", "value")
_NOT_PARAMS = {*LONG_COLUMNS, "label", "status", "t_diverged", "message", "wall_s", "dofs", "unit", "engine", "engine_reason"}


def parameter_columns(df: pd.DataFrame) -> list[str]:
    """The extra (parameter) columns of a long-format metrics frame, in order."""
    return [c for c in df.columns if c not in _NOT_PARAMS]


def team_values(df: pd.DataFrame, effort_signal: str = "tau_body") -> pd.DataFrame:
    """One value per sweep point, case, scheme, metric and dof group: RMS over the agents and the group's dofs.

    The dof groups (column ``dofs``) are those of ``shoal run``'s summary,
    ``"x, y"`` and ``"psi"``, so metres are never pooled with radians nor the
    positions' times with the heading's; ``unit`` is the value's unit (the
    control effort's follows ``effort_signal``).  NaN values are left out.
    """
    import pandas as pd

    from shoal.io.tables import DOF_GROUP_OF, group_unit

    keys = [*parameter_columns(df), "case", "scheme", "metric", "dofs"]
    per = df[df["agent"].astype(str) != "team"].copy()
    per["sq"] = per["value"].astype(float) ** 2
    per["dofs"] = per["dof"].astype(str).map(DOF_GROUP_OF).fillna(per["dof"].astype(str))
    g = per.groupby(keys, dropna=False, sort=False)["sq"]
    out = pd.DataFrame(g.mean().pow(0.5).rename("value").reset_index())
    out["unit"] = [group_unit(str(m), str(d), effort_signal) for m, d in zip(out["metric"], out["dofs"], strict=True)]
    return out


#: Without a manifest (a bare DataFrame), a parameter with at most this many distinct values is taken for a grid axis
#: (a line per scheme), one with more for a drawn key (one point per run).
MAX_CATEGORIES = 12
#: At most this many combinations of the other grid axes get traces of their own in a figure against one axis.
MAX_SERIES_SPLIT = 6
_ID_COLUMNS = ("run_id", "seed")


def scheme_labels(manifest: dict[str, Any] | None, runs: pd.DataFrame | None = None) -> dict[str, str]:
    """Scheme id -> the scenario's own label (its ``[[schemes]]`` ``label``, else the store's run rows)."""
    out: dict[str, str] = {}
    scen = (manifest or {}).get("scenario")
    content = scen.get("content") if isinstance(scen, dict) else None
    for entry in (content or {}).get("schemes") or []:
        if isinstance(entry, dict) and entry.get("id") is not None and entry.get("label"):
            out[str(entry["id"])] = str(entry["label"])
    if runs is not None and "label" in runs.columns:
        for sid, lab in zip(runs["scheme"].astype(str), runs["label"].astype(str), strict=True):
            if lab and lab != sid:
                out.setdefault(sid, lab)
    return out


def _label(scheme: Any, labels: dict[str, str]) -> str:
    return labels.get(str(scheme), SCHEME_LABELS.get(str(scheme), str(scheme)))


def _cell(value: Any) -> Any:
    """Integers (run ids, seeds, integer parameters) as integers, never as floats in exponent notation."""
    if isinstance(value, bool | np.bool_):
        return str(bool(value)).lower()
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float) and value.is_integer() and abs(value) >= 1e5:
        return str(int(value))
    return value


def _int_like(col: Any) -> bool:
    import pandas as pd

    return bool(pd.api.types.is_integer_dtype(col))


def swept_columns(team: pd.DataFrame, manifest: dict[str, Any] | None = None) -> list[str]:
    """The swept and drawn keys (parameter columns without run id and seed): grid keys first.

    The seeds drawn per run (``network.seed`` ...; ``[monte_carlo] seeds = "per-run"``) name a draw, as
    the run seed does: they are left out unless they are on the grid."""
    params = [c for c in parameter_columns(team) if c not in _ID_COLUMNS]
    grid = [k for k in ((manifest or {}).get("grid") or {}) if k in params]
    return grid + [c for c in params if c not in grid and c not in PER_RUN_SEED_KEYS]


def _categorical(team: pd.DataFrame, key: str, grid: Sequence[str]) -> bool:
    return key in grid or int(team[key].nunique(dropna=False)) <= MAX_CATEGORIES


def _sort_values(values: Sequence[Any]) -> list[Any]:
    vals = list(dict.fromkeys(values))
    try:
        return sorted(vals)
    except TypeError:
        return sorted(vals, key=str)


def _series(sub: pd.DataFrame, others: list[str]) -> list[tuple[str, pd.DataFrame]]:
    """(name suffix, rows) per combination of the other grid axes (pooled, and said so, when there are many)."""
    if not others:
        return [("", sub)]
    combos = sub.groupby(others, dropna=False, sort=True)
    if combos.ngroups > MAX_SERIES_SPLIT:
        return [(f" (pooled over {', '.join(others)})", sub)]
    out = []
    for key, frame in combos:
        values = key if isinstance(key, tuple) else (key,)
        out.append((" · " + ", ".join(f"{k} = {_cell(v)}" for k, v in zip(others, values, strict=True)), frame))
    return out


#: (title, dofs pooled) of the panels of a metric: the FDI's rates pool every dof; every other metric keeps positions
#: and heading apart (times too, as the run's summary does: never pooled over x, y and psi).
TIME_GROUPS: Final = (("", ("x", "y", "psi")),)
SPLIT_GROUPS: Final = (("x & y", ("x", "y")), ("ψ", ("psi",)))


def metric_groups(metric: str, effort_signal: str = "tau_body") -> list[tuple[str, tuple[str, ...], str]]:
    """(panel title, dofs pooled, unit) of the panels of ``metric`` in a figure against a swept key.

    >>> metric_groups("settling_time")
    [('x & y', ('x', 'y'), 's'), ('ψ', ('psi',), 's')]
    >>> [(t, u) for t, _, u in metric_groups("max_abs_control_effort", "u")]
    [('u_x & u_y', 'm/s²'), ('u_ψ', 'rad/s²')]
    """
    from shoal.plots.style import EFFORT_NAMES, ERROR_UNITS
    from shoal.report.html import EFFORT_METRICS, TIME_METRICS

    if metric in TIME_METRICS:
        return [(title, dofs, "s") for title, dofs in SPLIT_GROUPS]
    if metric in EFFORT_METRICS:
        _, _, names, units = EFFORT_NAMES.get(effort_signal, EFFORT_NAMES["tau_body"])
        return [(f"{names[0]} & {names[1]}", ("x", "y"), units[0]), (names[2], ("psi",), units[2])]
    if metric.startswith(("fdi_", "max_detection")):
        return [(TIME_GROUPS[0][0], TIME_GROUPS[0][1], "")]
    return [(title, dofs, ERROR_UNITS[0 if "x" in dofs else 2]) for title, dofs in SPLIT_GROUPS]


def group_values(df: pd.DataFrame, dofs: Sequence[str]) -> pd.DataFrame:
    """:func:`team_values` over the ``dofs`` only, pooled into one value (RMS over agents and those dofs)."""
    part = df[df["dof"].astype(str).isin(list(dofs))].copy()
    part["dof"] = dofs[0]  # one group, whatever team_values' own grouping of the dofs
    return team_values(part)


def _axis_title(key: str) -> str:
    from shoal.report.units import key_unit

    unit = key_unit(key)
    return f"{key} ({unit})" if unit else key


def _numeric_key(col: Any) -> bool:
    import pandas as pd

    return bool(pd.api.types.is_numeric_dtype(col) and not pd.api.types.is_bool_dtype(col))


def _traces(frame: pd.DataFrame, key: str, kind: str, name: str, colour: Any, first: bool) -> list[Any]:
    """The traces of one (scheme, case, series) in one panel: ``kind`` is "grid", "drawn" or "category"."""
    import plotly.graph_objects as go

    y = frame["value"].astype(float).tolist()
    text = [f"run {_cell(r)}" for r in frame["run_id"]] if "run_id" in frame.columns else None
    common = {"name": name, "legendgroup": name, "showlegend": first}
    if kind == "category":
        x = [str(_cell(v)) for v in frame[key].tolist()]
        if len(x) > len(set(x)):
            return [go.Box(x=x, y=y, boxpoints="all", jitter=0.3, pointpos=0, text=text, marker_color=colour,
                           hovertemplate="%{x}: %{y:.4g} %{text}<extra>%{fullData.name}</extra>", **common)]  # fmt: skip
        return [go.Scatter(x=x, y=y, mode="markers", marker={"color": colour, "size": 7}, **common)]
    xs = frame[key].astype(float)
    hover = "%{x:.4g}: %{y:.4g} %{text}<extra>%{fullData.name}</extra>"
    if kind == "drawn":  # random draws: points, never joined
        return [go.Scatter(x=xs.tolist(), y=y, mode="markers", text=text, hovertemplate=hover,
                           marker={"color": colour, "size": 5, "opacity": 0.7}, **common)]  # fmt: skip
    med = frame.assign(_x=xs, _y=frame["value"].astype(float)).groupby("_x", sort=True)["_y"].median()
    if len(med) == len(frame):  # one run per grid value: a line through the points
        return [go.Scatter(x=med.index.tolist(), y=med.tolist(), mode="lines+markers", marker_color=colour,
                           hovertemplate="%{x:.4g}: %{y:.4g}<extra>%{fullData.name}</extra>", **common)]  # fmt: skip
    # several runs per grid value (Monte-Carlo draws at each point): the points, and a line through their medians
    return [
        go.Scatter(x=xs.tolist(), y=y, mode="markers", text=text, hovertemplate=hover, legendgroup=name, showlegend=False,
                   name=name, marker={"color": colour, "size": 4, "opacity": 0.45}),
        go.Scatter(x=med.index.tolist(), y=med.tolist(), mode="lines+markers", marker_color=colour,
                   hovertemplate="%{x:.4g}: median %{y:.4g}<extra>%{fullData.name}</extra>", **common),
    ]  # fmt: skip


def _against_figure(
    metrics: pd.DataFrame,
    metric: str,
    key: str,
    grid: Sequence[str],
    labels: dict[str, str],
    effort_signal: str = "tau_body",
) -> Any:
    """``metric`` against the swept or drawn ``key``: a line per scheme over a grid, points for random draws.

    One panel per group of dofs (:func:`metric_groups`: positions and heading apart, with their units);
    a grid key is a numeric axis with a line per scheme (through the medians when Monte-Carlo draws
    repeat each grid point), a drawn key a numeric axis with one point per run, a non-numeric key
    (an integrator's name) a categorical axis.
    """
    from plotly.subplots import make_subplots

    groups = metric_groups(metric, effort_signal)
    sub_all = metrics[metrics["metric"] == metric]
    fig = make_subplots(rows=1, cols=len(groups), subplot_titles=[g[0] for g in groups] if len(groups) > 1 else None,
                        horizontal_spacing=0.12)  # fmt: skip
    numeric = _numeric_key(sub_all[key])
    kind = ("grid" if key in grid else "drawn") if numeric else "category"
    others = [g for g in grid if g != key]
    for col, (_, dofs, unit) in enumerate(groups, start=1):
        sub = group_values(sub_all, dofs)
        cases = [c for c in dict.fromkeys(sub["case"]) if c]
        for scheme in dict.fromkeys(sub["scheme"]):
            colour = SCHEME_COLOURS.get(str(scheme))
            for case in cases or [""]:
                s = sub[(sub["scheme"] == scheme) & (sub["case"] == case)]
                for suffix, frame in _series(s, others):
                    name = _label(scheme, labels) + (f" · case {case}" if case else "") + suffix
                    for trace in _traces(frame, key, kind, name, colour, first=col == 1):
                        fig.add_trace(trace, row=1, col=col)
        fig.update_yaxes(title_text=f"{metric} ({unit})" if unit else metric, tickformat="~g", row=1, col=col)
        xaxis: dict[str, Any] = {"title_text": _axis_title(key)}
        if kind == "category":
            xaxis.update(
                type="category", categoryorder="array", categoryarray=[str(_cell(v)) for v in _sort_values(sub[key].tolist())]
            )
        else:
            xaxis.update(type="linear", tickformat="~g")
        fig.update_xaxes(row=1, col=col, **xaxis)
    what = "draws: one point per run" if kind == "drawn" else "one point per run"
    pooled = "agents and dofs" if len(groups) == 1 else "agents; x & y pooled, ψ apart"
    fig.update_layout(
        title={"text": f"{metric} against {key} (team RMS over {pooled}; {what})", "x": 0.5, "font": {"size": 13}},
        boxmode="group",
        height=440,
        template="plotly_white",
        margin={"l": 70, "r": 20, "t": 70, "b": 60},
        legend={"orientation": "h", "y": -0.22},
    )
    return fig


def _box_figure(team: pd.DataFrame, metric: str, labels: dict[str, str] | None = None) -> Any:
    """Distribution of ``metric`` over the runs, per scheme (a sweep that draws initial states only)."""
    import plotly.graph_objects as go

    labels = labels or {}
    fig = go.Figure()
    sub = team[team["metric"] == metric]
    for scheme in dict.fromkeys(sub["scheme"]):
        s = sub[sub["scheme"] == scheme]
        text = [
            (f"run {_cell(row['run_id'])}" if "run_id" in s.columns else "") + (f", case {row['case']}" if row["case"] else "")
            for _, row in s.iterrows()
        ]
        fig.add_trace(
            go.Box(
                y=s["value"].astype(float).tolist(),
                name=_label(scheme, labels),
                marker_color=SCHEME_COLOURS.get(str(scheme)),
                boxpoints="all",
                jitter=0.4,
                pointpos=0,
                text=text,
                hovertemplate="%{y:.4g}<br>%{text}<extra></extra>",
            )
        )
    fig.update_layout(
        title={"text": f"{metric}: team RMS over agents, distribution over the runs", "x": 0.5},
        yaxis_title=metric,
        height=420,
        template="plotly_white",
        showlegend=False,
        margin={"l": 70, "r": 20, "t": 60, "b": 60},
    )
    return fig


def _relabel(rows: list[list[Any]], cols: Sequence[str], labels: dict[str, str]) -> list[list[Any]]:
    """Cells as :func:`_cell`, the ``scheme`` column with the scenario's labels."""
    j = list(cols).index("scheme") if "scheme" in cols else -1
    return [[_label(v, labels) if i == j else _cell(v) for i, v in enumerate(r)] for r in rows]


def _status_section(runs: pd.DataFrame, manifest: dict[str, Any] | None, labels: dict[str, str]) -> list[str]:
    """Run counts as ``shoal sweep`` gives them (a run = the whole scenario) and what did not finish."""
    has_id = "run_id" in runs.columns
    n_runs = int(runs["run_id"].nunique()) if has_id else len(runs)
    planned = int((manifest or {}).get("n_runs", n_runs))
    status = runs["status"].astype(str)
    bad = runs[status != "ok"]
    bad_runs = int(bad["run_id"].nunique()) if has_id else len(bad)
    counts = ", ".join(f"{int(v)} {k}" for k, v in status.value_counts().sort_index().items())
    parts = [
        f"<h2>Run status</h2><p>{n_runs} of {planned} runs in the store; {n_runs - bad_runs} with every case and scheme "
        f"ok. Per (run, case, scheme): {escape(counts)} ({len(runs)} simulations).</p>"
    ]
    if len(bad):
        cols = [c for c in (*parameter_columns(runs), "case", "scheme", "status", "t_diverged", "message") if c in bad.columns]
        rows = _relabel(bad[cols].astype(object).where(bad[cols].notna(), "").values.tolist(), cols, labels)
        parts.append("<div class='alert' id='diverged-alert'><b>Runs that did not finish</b></div>")
        parts.append(sortable_table(cols, rows, numeric=[c == "t_diverged" for c in cols], row_classes=["diverged"] * len(bad)))
    return parts


def render_sweep_report(
    metrics: pd.DataFrame,
    runs: pd.DataFrame | None = None,
    title: str = "sweep",
    worst: int = 10,
    manifest: dict[str, Any] | None = None,
) -> str:
    """HTML of a sweep report from long-format metrics with parameter columns.

    Per metric and dof group (x, y pooled; psi apart; with its unit): the
    team value (RMS over the agents and the group's dofs) of every run against
    each swept or drawn key (a box per grid value, one trace per scheme and,
    when there are few, per combination of the other grid axes; a scatter for
    a continuously drawn key), or its distribution per scheme when only
    initial states are drawn; a sortable table of the ``worst`` runs (largest
    value) and statistics per grid point and scheme.  Schemes carry the
    scenario's own labels; run ids and seeds are shown as integers.  The run
    count is that of whole runs, as ``shoal sweep`` prints it; the
    (run, case, scheme) that did not finish are listed first.
    """

    missing = [c for c in LONG_COLUMNS if c not in metrics.columns]
    if missing:
        raise ShoalError(f"sweep metrics need the columns {', '.join(LONG_COLUMNS)}; missing {', '.join(missing)}")
    metrics = metrics.copy()
    metrics["case"] = metrics["case"].fillna("").astype(str)
    from shoal.io.tables import effort_signal_of

    labels = scheme_labels(manifest, runs)
    params = parameter_columns(metrics)
    scen_content = (manifest or {}).get("scenario")
    team = team_values(metrics, effort_signal_of(scen_content.get("content") if isinstance(scen_content, dict) else None))
    swept = swept_columns(team, manifest)
    if manifest:
        grid = [k for k in (manifest.get("grid") or {}) if k in swept]
    else:
        grid = [k for k in swept if _categorical(team, k, ())]
    effort_signal = _effort_signal(manifest)
    parts = [f"<h1>Sweep report: {escape(title)}</h1>"]
    if manifest:
        scen = manifest.get("scenario", {})
        name = scen.get("name", "") if isinstance(scen, dict) else str(scen)
        mc = manifest.get("monte_carlo")
        what = f" · Monte-Carlo N = {mc.get('n')}, seed {mc.get('seed')}" if isinstance(mc, dict) else ""
        parts.append(
            f"<p class='small muted'>scenario {escape(str(name))}{escape(what)} · swept or drawn keys: "
            f"{escape(', '.join(swept) or '—')}</p>"
        )
    if runs is not None and len(runs):
        parts += _status_section(runs, manifest, labels)
    from shoal.report.sweep_fdi import fdi_sweep_section

    fdi_parts = fdi_sweep_section(metrics, grid, labels, PLOTLY_CONFIG)
    parts += fdi_parts
    present = [m for m in METRIC_ORDER if m in set(team["metric"])] + sorted(set(team["metric"]) - set(METRIC_ORDER))
    if fdi_parts:  # pooled rates above; a team RMS of 0/1 flags would mislead
        present = [m for m in present if not m.startswith("fdi_")]
    fig_id = 0
    k = 0
    for metric in present:
        groups = list(dict.fromkeys(team.loc[team["metric"] == metric, "dofs"]))
        units = [str(team.loc[(team["metric"] == metric) & (team["dofs"] == g), "unit"].iloc[0]) for g in groups]
        parts.append(f"<h2>{escape(metric)} ({escape(', '.join(f'{g}: {u}' for g, u in zip(groups, units, strict=True)))})</h2>")
        # the figures: one panel per dof group (x & y pooled, psi apart), each in its unit
        figures = [_against_figure(metrics, metric, key, grid, labels, effort_signal) for key in swept]
        for g in groups if not figures else []:
            one = team[(team["metric"] == metric) & (team["dofs"] == g)]
            figures.append(_box_figure(one, metric, labels))
        for fig in figures:
            parts.append(fig.to_html(full_html=False, include_plotlyjs=False, div_id=f"sweep-{fig_id}", config=PLOTLY_CONFIG))
            fig_id += 1
        for g, unit in zip(groups, units, strict=True):  # the tables: per dof group, never metres with radians
            part = team[(team["metric"] == metric) & (team["dofs"] == g)]
            sub = part[np.isfinite(part["value"].astype(float))].sort_values("value", ascending=False).head(worst)
            cols = [*params, "case", "scheme", "value"]
            rows = _relabel(sub[cols].astype(object).values.tolist(), cols, labels)
            numeric = [c == "value" or (_is_num(sub[c]) and not _int_like(sub[c]) and c not in _ID_COLUMNS) for c in cols]
            parts.append(f"<h4>Worst {len(sub)} (largest team value): {escape(metric)}, {escape(g)} ({escape(unit)})</h4>")
            parts.append(sortable_table(cols, rows, numeric=numeric, table_id=f"worst-{k}"))
            by = [*grid, "case", "scheme"]
            desc = part.groupby(by, sort=True, dropna=False)["value"].describe()
            drows = []
            for key, row in desc.iterrows():
                cells = list(key) if isinstance(key, tuple) else [key]
                drows.append([*_relabel([cells], by, labels)[0], *row.tolist()])
            heads = (*by, *(f"{c} (n)" if c == "count" else c for c in desc.columns))
            what = f"{'grid point and ' if grid else ''}scheme"
            parts.append(f"<h4>Statistics over the runs of each {what}: {escape(metric)}, {escape(g)} ({escape(unit)})</h4>")
            parts.append(
                sortable_table(heads, drows, numeric=(*([False] * len(by)), *([True] * len(desc.columns))), table_id=f"stats-{k}")
            )
            k += 1
    return _page(f"shoal sweep report: {title}", "".join(parts))


def _effort_signal(manifest: dict[str, Any] | None) -> str:
    """The ``[metrics] effort_signal`` of the swept scenario (the schema's default when the manifest has none)."""
    scen = (manifest or {}).get("scenario")
    content = scen.get("content") if isinstance(scen, dict) else None
    metrics = (content or {}).get("metrics") if isinstance(content, dict) else None
    value = metrics.get("effort_signal") if isinstance(metrics, dict) else None
    return str(value) if value else "tau_body"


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

    from shoal.io.store import SweepStore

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

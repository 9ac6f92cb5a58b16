"""``report.html``: one self-contained, offline page describing a run directory.

Everything is embedded: plotly.js (once, in ``<head>``), the figures of
``figures/`` as data URIs, the CSS, a small table sorter and an error trap
(``window.__shoal_errors``, written into ``#shoal-errors`` on load).  No
``http(s)://`` resource is referenced, so the file works offline.
"""

from __future__ import annotations

import base64
import datetime as _dt
import math
from collections.abc import Iterable, Sequence
from html import escape
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shoal.plots.figures import EFFORT_UNITS, SCHEME_COLOURS, SCHEME_LABELS
from shoal.report.assets import CSS, ERROR_TRAP_JS, SORTER_JS
from shoal.report.data import CaseInfo, RunDir, RunRecord, load_run_dir
from shoal.report.graph_svg import graph_svg

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

AGENT_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
SCHEME_DASHES = ("solid", "dash", "dot", "dashdot", "longdash", "longdashdot")
METRIC_ORDER = (
    "settling_time",
    "steady_state_error",
    "max_error",
    "max_abs_control_effort",
    "max_error_after_fault",
    "recovery_time",
    "max_abs_control_effort_after_fault",
)
MAX_POINTS = 800
PLOTLY_CONFIG = {"displaylogo": False, "responsive": True, "toImageButtonOptions": {"format": "png", "scale": 2}}


def agent_colour(agent: int) -> str:
    """Colour of 1-based ``agent`` (matplotlib's tab10, as the trajectory figures)."""
    return AGENT_COLOURS[(agent - 1) % len(AGENT_COLOURS)]


def fmt(x: Any) -> str:
    """A number for a table cell: 4 significant digits, ``—`` for NaN / missing."""
    if x is None:
        return "—"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return escape(str(x))
    if not math.isfinite(v):
        return "—"
    if v == 0:
        return "0"
    if abs(v) < 1e-2 or abs(v) >= 1e5:
        return f"{v:.3e}"
    return f"{v:.4g}"


def _num_td(x: Any) -> str:
    try:
        v = float(x)
        sort = repr(v) if math.isfinite(v) else ""
    except (TypeError, ValueError):
        sort = ""
    return f'<td class="num" data-sort="{sort}">{fmt(x)}</td>'


def sortable_table(
    headers: Sequence[str],
    rows: Iterable[Sequence[Any]],
    *,
    numeric: Sequence[bool] | None = None,
    row_classes: Sequence[str] | None = None,
    table_id: str = "",
) -> str:
    """HTML of a ``table.sortable``; numeric columns get ``data-sort`` keys and right alignment."""
    rows = list(rows)
    if numeric is None:
        numeric = [False] * len(headers)
    idattr = f' id="{escape(table_id)}"' if table_id else ""
    out = [f'<table class="sortable"{idattr}><thead><tr>']
    out.extend(f'<th aria-sort="none">{escape(h)}</th>' for h in headers)
    out.append("</tr></thead><tbody>")
    for k, r in enumerate(rows):
        cls = f' class="{row_classes[k]}"' if row_classes and row_classes[k] else ""
        out.append(f"<tr{cls}>")
        for v, is_num in zip(r, numeric, strict=False):
            out.append(_num_td(v) if is_num else f"<td>{v if isinstance(v, _Raw) else escape(str(v))}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    return "".join(out)


class _Raw(str):
    """A table cell that is already HTML."""


def _scheme_label(run: RunRecord) -> str:
    return run.label if run.label and run.label != run.scheme else SCHEME_LABELS.get(run.scheme, run.scheme)


def _status_cell(run: RunRecord) -> _Raw:
    if run.ok:
        return _Raw('<span class="badge ok">ok</span>')
    when = f" at t = {run.t_diverged:.2f} s" if run.t_diverged is not None else ""
    return _Raw(f'<span class="badge bad">{escape(run.status)}</span>{escape(when)}')


# ---------------------------------------------------------------------------- plots


def _decimate(n: int) -> slice:
    return slice(None, None, max(1, math.ceil(n / MAX_POINTS)))


def _round(a: np.ndarray) -> np.ndarray:
    """float32 copy: plotly >= 6 embeds it as base64 binary, about half the size of JSON text."""
    return np.ascontiguousarray(a, dtype=np.float32)


def _scheme_menu(groups: list[list[int]], n_traces: int, labels: list[str], always: Sequence[int] = ()) -> list[dict[str, Any]]:
    """A plotly dropdown: one button per scheme (its traces visible) plus "all schemes"."""
    buttons = []
    for label, idx in [("all schemes", [i for g in groups for i in g]), *zip(labels, groups, strict=True)]:
        vis = [False] * n_traces
        for i in [*idx, *always]:
            vis[i] = True
        buttons.append({"label": label, "method": "restyle", "args": [{"visible": vis}]})
    return [
        {
            "buttons": buttons,
            "direction": "down",
            "x": 0.0,
            "xanchor": "left",
            "y": 1.14,
            "yanchor": "bottom",
            "showactive": True,
            "active": 1 if len(groups) > 1 else 0,
        }
    ]


def time_series_figure(run_dir: RunDir, runs: Sequence[RunRecord], kind: str) -> Any:
    """Interactive errors (``kind="errors"``) or control efforts (``"efforts"``) of one case.

    Rows are the dofs; one trace per (scheme, agent), coloured by agent and dashed by
    scheme; the legend toggles an agent (all its traces), the dropdown picks the scheme.
    """
    from plotly.subplots import make_subplots

    case = runs[0].case
    info = run_dir.cases.get(case)
    spec = info.spec if info is not None else run_dir.scenario.spec
    mspec = spec.metrics
    if kind == "errors":
        var = "error_formation" if mspec.error_reference == "formation" else "error_desired"
        units = ("m", "m", "rad")
        names = ("e_x", "e_y", "e_psi")
        title = "Tracking errors " + ("z1 - (z0 + sigma)" if mspec.error_reference == "formation" else "z1 - z1d")
    else:
        var = {"tau_body": "tau", "tau_earth": "tau_earth", "u": "u"}[mspec.effort_signal]
        units = EFFORT_UNITS[mspec.effort_signal]
        names = ("surge", "sway", "yaw") if var != "u" else ("u_x", "u_y", "u_psi")
        title = f"Control efforts ({mspec.effort_signal})"
    fig = make_subplots(rows=3, cols=1, shared_xaxes=True, vertical_spacing=0.05)
    groups: list[list[int]] = []
    k = 0
    onsets = info.fault_onsets() if info is not None else {}
    for s, run in enumerate(runs):
        idx: list[int] = []
        t = run_dir.time(run)
        if t.size == 0:
            groups.append(idx)
            continue
        data = run_dir.series(run, var)
        sl = _decimate(t.size)
        label = _scheme_label(run)
        for a in range(data.shape[1]):
            agent = a + 1
            for d in range(3):
                fig.add_trace(
                    {
                        "type": "scatter",
                        "mode": "lines",
                        "x": _round(t[sl]),
                        "y": _round(data[sl, a, d]),
                        "name": f"agent {agent} · {label}",
                        "legendgroup": f"agent{agent}",
                        "showlegend": d == 0,
                        "line": {"color": agent_colour(agent), "dash": SCHEME_DASHES[s % len(SCHEME_DASHES)], "width": 1.3},
                        "hovertemplate": f"agent {agent} ({escape(label)})<br>t = %{{x:.2f}} s<br>"
                        f"{names[d]} = %{{y:.4g}} {units[d]}"
                        "<extra></extra>",
                        "visible": s == 0 or len(runs) == 1,
                    },
                    row=d + 1,
                    col=1,
                )
                idx.append(k)
                k += 1
        groups.append(idx)
    for d in range(3):
        fig.update_yaxes(title_text=f"{names[d]} ({units[d]})", row=d + 1, col=1)
    fig.update_xaxes(title_text="time (s)", row=3, col=1)
    shapes = []
    for t_f in sorted(set(onsets.values())):
        for d in range(3):
            shapes.append(
                {
                    "type": "line",
                    "xref": f"x{'' if d == 0 else d + 1}",
                    "yref": f"y{'' if d == 0 else d + 1} domain",
                    "x0": t_f,
                    "x1": t_f,
                    "y0": 0,
                    "y1": 1,
                    "line": {"color": "#c62828", "width": 1, "dash": "dot"},
                }
            )
    fig.update_layout(
        title={"text": title, "x": 0.5},
        height=640,
        margin={"l": 70, "r": 20, "t": 90, "b": 50},
        legend={"groupclick": "togglegroup", "font": {"size": 10}},
        hovermode="closest",
        template="plotly_white",
        shapes=shapes,
        updatemenus=_scheme_menu(groups, k, [_scheme_label(r) for r in runs]) if len(runs) > 1 else [],
    )
    return fig


def paths_figure(run_dir: RunDir, runs: Sequence[RunRecord]) -> Any:
    """The fleet's paths in the plane (y east horizontal, x north vertical), with the leader."""
    import plotly.graph_objects as go

    fig = go.Figure()
    groups: list[list[int]] = []
    k = 0
    case = runs[0].case
    info = run_dir.cases.get(case)
    onsets = info.fault_onsets() if info is not None else {}
    for s, run in enumerate(runs):
        idx: list[int] = []
        t = run_dir.time(run)
        if t.size == 0:
            groups.append(idx)
            continue
        eta = run_dir.series(run, "eta")
        lead = run_dir.series(run, "leader")
        sl = _decimate(t.size)
        label = _scheme_label(run)
        vis = s == 0 or len(runs) == 1
        fig.add_trace(
            go.Scatter(
                x=_round(lead[sl, 1]),
                y=_round(lead[sl, 0]),
                mode="lines",
                name=f"virtual leader · {label}",
                legendgroup="leader",
                line={"color": "black", "dash": "dash", "width": 1.2},
                visible=vis,
                customdata=_round(t[sl]),
                hovertemplate="leader<br>t = %{customdata:.2f} s<br>x = %{y:.2f} m, y = %{x:.2f} m<extra></extra>",
            )
        )
        idx.append(k)
        k += 1
        for a in range(eta.shape[1]):
            agent = a + 1
            fig.add_trace(
                go.Scatter(
                    x=_round(eta[sl, a, 1]),
                    y=_round(eta[sl, a, 0]),
                    mode="lines",
                    name=f"agent {agent} · {label}",
                    legendgroup=f"agent{agent}",
                    line={"color": agent_colour(agent), "dash": SCHEME_DASHES[s % len(SCHEME_DASHES)], "width": 1.3},
                    customdata=_round(t[sl]),
                    hovertemplate=f"agent {agent} ({escape(label)})<br>t = %{{customdata:.2f}} s<br>x = %{{y:.2f}} m, "
                    "y = %{x:.2f} m<extra></extra>",
                    visible=vis,
                )
            )
            idx.append(k)
            k += 1
            if agent in onsets:
                j = int(np.searchsorted(t, onsets[agent]))
                if j < t.size:
                    fig.add_trace(
                        go.Scatter(
                            x=[float(eta[j, a, 1])],
                            y=[float(eta[j, a, 0])],
                            mode="markers",
                            legendgroup=f"agent{agent}",
                            showlegend=False,
                            marker={"symbol": "x", "size": 11, "color": "#c62828"},
                            visible=vis,
                            name=f"fault onset agent {agent}",
                            hovertemplate=f"fault onset, agent {agent}, t = {onsets[agent]:g} s<extra></extra>",
                        )
                    )
                    idx.append(k)
                    k += 1
        groups.append(idx)
    fig.update_layout(
        title={"text": "Paths in the plane (× = fault onset)", "x": 0.5},
        xaxis_title="y, east (m)",
        yaxis_title="x, north (m)",
        yaxis={"scaleanchor": "x", "scaleratio": 1},
        height=620,
        margin={"l": 70, "r": 20, "t": 90, "b": 50},
        legend={"groupclick": "togglegroup", "font": {"size": 10}},
        template="plotly_white",
        updatemenus=_scheme_menu(groups, k, [_scheme_label(r) for r in runs]) if len(runs) > 1 else [],
    )
    return fig


def _fig_html(fig: Any, div_id: str) -> str:
    html: str = fig.to_html(full_html=False, include_plotlyjs=False, div_id=div_id, config=PLOTLY_CONFIG)
    return f'<div class="plot">{html}</div>'


# ---------------------------------------------------------------------------- scenario in words


def _kv_table(items: Iterable[tuple[str, Any]]) -> str:
    rows = "".join(f"<tr><th>{escape(str(k))}</th><td>{escape(_plain(v))}</td></tr>" for k, v in items)
    return f"<table>{rows}</table>"


def _plain(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, dict):
        return ", ".join(f"{k} = {_plain(x)}" for k, x in v.items() if x is not None) or "—"
    if isinstance(v, list | tuple):
        return ", ".join(_plain(x) for x in v)
    return str(v)


def _fault_words(f: dict[str, Any]) -> str:
    kind = {"loe": "loss of effectiveness", "float": "float", "lock": "lock-in-place", "hard_over": "hard-over"}.get(
        f["kind"], f["kind"]
    )
    what = f"agent {f['agent']}: {kind} of {_plain(f['actuator'])} actuator(s) from t_F = {f['onset']:g} s"
    if f["kind"] == "loe":
        what += (
            f", effectiveness k(t) = {f['effectiveness']}"
            if f.get("effectiveness")
            else f", severity {100 * f['severity']:.0f} %"
        )
    if f["kind"] == "hard_over":
        what += f" ({f.get('hard_over', 'max')})"
    return what


def scenario_section(run_dir: RunDir, case: str, info: CaseInfo) -> str:
    """The scenario of one case in words: fleet, graph picture, offsets, reference, faults, FDI, gains."""
    spec = info.spec
    faulty = sorted(info.fault_onsets())
    out = []
    if info.description:
        out.append(f"<p>{escape(info.description)}</p>")
    rows = []
    for a in range(info.n_agents):
        s = info.offsets[a]
        fl = [f for f in info.faults if int(f["agent"]) == a + 1]
        rows.append(
            [
                str(a + 1),
                info.vehicles[a],
                float(s[0]),
                float(s[1]),
                float(s[2]) if s.size > 2 else 0.0,
                "yes" if info.pinning[a] > 0 else "no",
                ", ".join(str(j) for j, i, _ in info.edges if i == a + 1) or "—",
                "; ".join(_fault_words(f) for f in fl) or "—",
            ]
        )
    fleet = sortable_table(
        ("agent", "vehicle model", "σx (m)", "σy (m)", "σψ (rad)", "hears leader", "receives from", "fault"),
        rows,
        numeric=(True, False, True, True, True, False, False, False),
    )
    graph = graph_svg(info, faulty=faulty)
    legend = (
        '<p class="small muted">Graph '
        f"<b>{escape(info.graph_name)}</b> ({'undirected' if info.undirected else 'directed'}): arrows j→i mean agent i "
        "receives from j; blue dashed arrows and rings: pinned agents (hear the virtual leader L); red: faulty agents.</p>"
    )
    out.append(f'<div class="grid"><div>{graph}{legend}</div><div><h4>Fleet and formation offsets</h4>{fleet}</div></div>')
    ref = info.reference
    out.append(
        "<h4>Virtual leader (reference)</h4>" + _kv_table([("x(t) (m)", ref[0]), ("y(t) (m)", ref[1]), ("ψ(t) (rad)", ref[2])])
    )
    if info.faults:
        out.append("<h4>Faults (plant side, what really happens)</h4><ul>")
        out.extend(f"<li>{escape(_fault_words(f))}</li>" for f in info.faults)
        out.append(
            f"</ul><p class='small muted'>Fault model frame: {escape(spec.fault_model.frame)}"
            + (f", actuator limits {escape(_plain(spec.fault_model.limits))}" if spec.fault_model.limits else "")
            + "</p>"
        )
    if info.faults or info.fdi_reports:
        out.append(f"<h4>FDI model (what the controller is told): mode <code>{escape(info.fdi_mode)}</code></h4>")
        if info.fdi_reports:
            fdi_rows = [
                [
                    str(r["agent"]),
                    float(r["detected_at"]),
                    *(100 * float(x) for x in r["severity"]),
                    "yes" if r["agent"] in faulty else "no (false alarm)",
                ]
                for r in info.fdi_reports
            ]
            out.append(
                sortable_table(
                    ("agent reported", "detected at t_c (s)", "f̂ surge (%)", "f̂ sway (%)", "f̂ yaw (%)", "faulty"),
                    fdi_rows,
                    numeric=(True, True, True, True, True, False),
                )
            )
            missed = [a for a in faulty if a not in {int(r["agent"]) for r in info.fdi_reports}]
            if missed:
                out.append(f"<p>Missed by the FDI module (never reported): agent(s) {', '.join(map(str, missed))}.</p>")
        else:
            out.append("<p>No FDI report: the controller is never told about the faults.</p>")
        out.append("<p class='small muted'>Compensation [ftc]: " + escape(_plain(spec.ftc.model_dump())) + "</p>")
    ctrl = spec.controller.model_dump()
    md = ctrl.pop("md", {})
    out.append("<h4>Controller gains and open choices</h4><div class='grid'>")
    out.append("<div><b>[controller]</b>" + _kv_table(ctrl.items()) + "</div>")
    out.append("<div><b>[controller.md]</b> (model-dependent baseline)" + _kv_table(md.items()) + "</div>")
    out.append("<div><b>[metrics]</b>" + _kv_table(spec.metrics.model_dump().items()) + "</div>")
    out.append("<div><b>[simulation]</b>" + _kv_table(spec.simulation.model_dump().items()))
    out.append("<b>[uncertainty]</b>" + _kv_table(spec.uncertainty.model_dump().items()) + "</div></div>")
    srows = []
    for sch in spec.schemes:
        d = sch.model_dump()
        over = {k: v for k, v in d.items() if k not in ("id", "label") and v}
        srows.append([sch.id, sch.label or sch.id, _plain(over) if over else "— (base settings)"])
    out.append("<h4>Schemes compared</h4>" + sortable_table(("id", "label", "overrides of the base settings"), srows))
    return "".join(out)


# ---------------------------------------------------------------------------- metric tables


def team_rows(metrics: pd.DataFrame, case: str) -> tuple[list[str], list[list[Any]]]:
    """Team RMS over agents and dofs per scheme (as the thesis' team tables)."""
    df = metrics[(metrics["case"] == case) & (metrics["agent"] != "team")]
    present = [m for m in METRIC_ORDER if m in set(df["metric"])] + sorted(set(df["metric"]) - set(METRIC_ORDER))
    rows = []
    for scheme in dict.fromkeys(df["scheme"]):
        row: list[Any] = [scheme]
        for m in present:
            v = df[(df["scheme"] == scheme) & (df["metric"] == m)]["value"].to_numpy(dtype=float)
            v = v[np.isfinite(v)]
            row.append(float(np.sqrt(np.mean(v**2))) if v.size else float("nan"))
        rows.append(row)
    return present, rows


def metric_tables(run_dir: RunDir, case: str) -> str:
    """Team table and the per-agent table (one row per scheme, agent, dof; one column per metric)."""
    df = run_dir.metrics
    if df.empty or case not in set(df["case"]):
        return "<p class='muted'>No metrics for this case (every run diverged or none finished).</p>"
    present, trows = team_rows(df, case)
    team = sortable_table(("scheme", *present), trows, numeric=(False, *([True] * len(present))), table_id=f"team-{case}")
    sub = df[df["case"] == case]
    piv = sub.pivot_table(index=["scheme", "agent", "dof"], columns="metric", values="value", aggfunc="first", sort=False)
    cols = [m for m in present if m in piv.columns]
    rows = [[s, a, d, *(piv.loc[(s, a, d), m] for m in cols)] for (s, a, d) in piv.index]
    per_agent = sortable_table(
        ("scheme", "agent", "dof", *cols), rows, numeric=(False, True, False, *([True] * len(cols))), table_id=f"metrics-{case}"
    )
    return (
        "<h4>Team (RMS over agents and dofs)</h4>"
        + team
        + "<details><summary>Per agent and dof (agent = team: RMS over agents) — click a header to sort</summary>"
        + per_agent
        + "</details>"
    )


# ---------------------------------------------------------------------------- page


def _static_figures(run_dir: RunDir, case: str) -> str:
    fig_dir = run_dir.path / "figures"
    tag = f"case{case}_" if case else ""
    imgs = []
    for kind in ("errors", "efforts", "trajectories"):
        p = fig_dir / f"{tag}{kind}.png"
        if p.is_file():
            b64 = base64.b64encode(p.read_bytes()).decode("ascii")
            imgs.append(f'<p><img class="static" alt="{escape(p.name)}" src="data:image/png;base64,{b64}"></p>')
    if not imgs:
        return ""
    return "<details><summary>Static figures (figures/*.png)</summary>" + "".join(imgs) + "</details>"


def _page(title: str, body: str) -> str:
    from plotly.offline import get_plotlyjs

    return (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{escape(title)}</title><style>{CSS}</style>"
        f"<script>{ERROR_TRAP_JS}</script><script>{SORTER_JS}</script>"
        f"<script type='text/javascript'>{get_plotlyjs()}</script></head><body>"
        f"{body}"
        "<p id='shoal-status' class='small muted' data-plots-rendered='0'></p>"
        "<pre id='shoal-errors' data-count='-1' hidden></pre>"
        "</body></html>\n"
    )


def render_report(run_dir: RunDir) -> str:
    """The HTML text of the report of a run directory."""
    from shoal import __version__

    s = run_dir.scenario.spec.scenario
    cases = run_dir.case_labels()
    parts = [f"<h1>{escape(run_dir.name)}</h1>"]
    if s.title:
        parts.append(f"<p><b>{escape(s.title)}</b></p>")
    if s.description:
        parts.append(f"<p>{escape(s.description)}</p>")
    meta = f"shoal {__version__} · run directory <code>{escape(str(run_dir.path))}</code> · report written "
    meta += _dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    if s.thesis_section:
        meta += f" · thesis section {escape(s.thesis_section)}"
    parts.append(f"<p class='small muted'>{meta}</p>")
    if s.notes:
        parts.append(f"<p class='small'><b>Notes:</b> {escape(s.notes)}</p>")
    if len(cases) > 1:
        parts.append("<nav>" + "".join(f"<a href='#case-{escape(c)}'>case {escape(c)}</a>" for c in cases) + "</nav>")
    bad = [r for r in run_dir.runs if not r.ok]
    if bad:
        parts.append(
            "<div class='alert' id='diverged-alert'><b>"
            + f"{len(bad)} of {len(run_dir.runs)} run(s) did not finish:</b> "
            + "; ".join(
                f"case {escape(r.case)} · {escape(_scheme_label(r))}: {escape(r.status)}"
                + (f" at t = {r.t_diverged:.2f} s" if r.t_diverged is not None else "")
                for r in bad
            )
            + ". Their metrics are not computed; their time series stop at the divergence.</div>"
        )
    parts.append("<h2>Run status</h2>")
    parts.append(
        sortable_table(
            ("case", "scheme", "label", "status", "message"),
            [[r.case or "—", r.scheme, _scheme_label(r), _status_cell(r), r.message] for r in run_dir.runs],
            row_classes=["" if r.ok else "diverged" for r in run_dir.runs],
            table_id="runs",
        )
    )
    for ci, case in enumerate(cases):
        info = run_dir.cases.get(case)
        runs = run_dir.runs_of(case)
        head = f"Case {escape(case)}" if case else "Scenario"
        parts.append(f"<h2 id='case-{escape(case)}'>{head}</h2>")
        if info is not None:
            parts.append(scenario_section(run_dir, case, info))
        parts.append("<h3>Metrics</h3>" + metric_tables(run_dir, case))
        if runs and run_dir.timeseries is not None:
            parts.append(
                "<h3>Interactive plots</h3><p class='small muted'>Drag to zoom, double-click to reset, hover for values; "
                "click an agent in the legend to hide or show it (double-click: only it); the menu at the top left picks "
                "the scheme. Line style tells the schemes apart when all are shown: "
                + ", ".join(f"{SCHEME_DASHES[k % len(SCHEME_DASHES)]} = {escape(_scheme_label(r))}" for k, r in enumerate(runs))
                + ".</p>"
            )
            parts.append(_fig_html(time_series_figure(run_dir, runs, "errors"), f"errors-{ci}"))
            parts.append(_fig_html(time_series_figure(run_dir, runs, "efforts"), f"efforts-{ci}"))
            parts.append(_fig_html(paths_figure(run_dir, runs), f"paths-{ci}"))
        parts.append(_static_figures(run_dir, case))
    return _page(f"shoal report: {run_dir.name}", "".join(parts))


def write_run_report(run_dir: Path | str, out: Path | None = None) -> Path:
    """Write ``RUN_DIR/report.html`` (or ``out``) for a ``shoal run`` directory; return its path."""
    root = Path(run_dir)
    text = render_report(load_run_dir(root))
    path = out if out is not None else root / "report.html"
    _atomic_write(path, text)
    return path


def _atomic_write(path: Path, text: str) -> None:
    from shoal.io.outputs import write_text

    write_text(path, text)  # atomic, follows the umask


__all__ = ["SCHEME_COLOURS", "fmt", "render_report", "sortable_table", "write_run_report"]

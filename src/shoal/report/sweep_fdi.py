"""The FDI section of a sweep report: the computed FDI against the truth over the sweep.

From the per-agent, per-actuator ``fdi_*`` rows of the sweep's metrics
(:func:`shoal.study.fdi_table.fdi_metrics` computes them; the ``dof`` column is the actuator):

* the distribution of the detection delay (a histogram per scheme);
* against each swept key: the false alarms per hour of fault-free operation (mean over the
  agents and actuators that had fault-free time), the missed-detection rate (missed / faulty
  actuators) and the mean absolute severity error;
* an ROC curve when the grid sweeps a threshold key (``fdi.estimator.n_sigma`` or
  ``fdi.estimator.floor``): per threshold value, the detection rate (1 - missed rate)
  against the false alarms per hour, one curve per scheme and combination of the other keys.

The rows are pooled over agents and actuators, never RMS'd (a rate is a mean of 0/1 flags).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd

#: Grid keys that move the estimator's threshold (an ROC curve is drawn over the first swept one).
THRESHOLD_KEYS = ("fdi.estimator.n_sigma", "fdi.estimator.floor")

#: (column of the summary, metric it pools, how, axis title)
RATES = (
    ("false_alarms_per_hour", "fdi_false_alarms_per_hour", "mean", "false alarms per hour of fault-free operation"),
    ("missed_rate", "fdi_missed", "mean", "missed-detection rate"),
    ("abs_severity_error", "fdi_severity_error", "mean_abs", "mean |severity error|"),
    ("detection_delay", "fdi_detection_delay", "mean", "mean detection delay (s)"),
)


def fdi_rows(metrics: pd.DataFrame) -> pd.DataFrame:
    """The per-agent ``fdi_*`` rows of a long-format metrics frame (team rows dropped)."""
    sub = metrics[metrics["metric"].astype(str).str.startswith("fdi_")]
    return sub[sub["agent"].astype(str) != "team"]


def pooled(rows: pd.DataFrame, by: Sequence[str]) -> pd.DataFrame:
    """One row per ``by`` group with the pooled rates of :data:`RATES` (finite values only)."""
    import pandas as pd

    out: dict[tuple[Any, ...], dict[str, float]] = {}
    keys = list(by)
    for name, metric, how, _ in RATES:
        sub = rows[rows["metric"] == metric].copy()
        sub["v"] = sub["value"].astype(float)
        sub = sub[np.isfinite(sub["v"])]
        if how == "mean_abs":
            sub["v"] = sub["v"].abs()
        groups = sub.groupby(keys, dropna=False, sort=True)["v"] if keys else [((), sub["v"])]
        for key, vals in groups:
            k = key if isinstance(key, tuple) else (key,)
            out.setdefault(k, {})[name] = float(np.mean(vals)) if len(vals) else float("nan")
    records = [{**dict(zip(keys, k, strict=True)), **v} for k, v in out.items()]
    frame = pd.DataFrame(records, columns=[*keys, *(r[0] for r in RATES)])
    return frame.sort_values(keys) if keys else frame


def threshold_key(grid: Sequence[str]) -> str | None:
    """The first swept key that moves the threshold, or None."""
    return next((k for k in grid if k in THRESHOLD_KEYS), None)


def _label(scheme: Any, labels: dict[str, str]) -> str:
    return labels.get(str(scheme), str(scheme))


def _histogram(rows: pd.DataFrame, labels: dict[str, str]) -> Any:
    import plotly.graph_objects as go

    fig = go.Figure()
    d = rows[rows["metric"] == "fdi_detection_delay"]
    for scheme in dict.fromkeys(d["scheme"]):
        v = d[d["scheme"] == scheme]["value"].astype(float)
        fig.add_trace(go.Histogram(x=v[np.isfinite(v)].tolist(), name=_label(scheme, labels), opacity=0.7, nbinsx=30))
    fig.update_layout(
        title={"text": "Detection delay (isolation − onset), every detected faulty actuator of every run", "x": 0.5},
        xaxis_title="detection delay (s)",
        yaxis_title="count",
        barmode="overlay",
        height=380,
        template="plotly_white",
        margin={"l": 70, "r": 20, "t": 60, "b": 60},
    )
    return fig


def _against(summary: pd.DataFrame, key: str, others: list[str], labels: dict[str, str]) -> Any:
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    titles = [r[3] for r in RATES[:3]]
    fig = make_subplots(rows=1, cols=3, subplot_titles=titles)
    group = ["scheme", *others]
    for gkey, s in summary.groupby(group, dropna=False, sort=True):
        g = gkey if isinstance(gkey, tuple) else (gkey,)
        name = _label(g[0], labels) + "".join(f" · {k} = {v}" for k, v in zip(others, g[1:], strict=True))
        s = s.sort_values(key)
        for j, (col, _, _, _) in enumerate(RATES[:3]):
            fig.add_trace(
                go.Scatter(x=s[key].tolist(), y=s[col].tolist(), mode="lines+markers", name=name, legendgroup=name,
                           showlegend=j == 0),
                row=1, col=j + 1,
            )  # fmt: skip
    fig.update_xaxes(title_text=key)
    fig.update_layout(
        title={"text": f"The computed FDI against {key} (pooled over agents, actuators and the other runs)", "x": 0.5},
        height=400,
        template="plotly_white",
        margin={"l": 60, "r": 20, "t": 80, "b": 60},
    )
    return fig


def _roc(summary: pd.DataFrame, key: str, others: list[str], labels: dict[str, str]) -> Any:
    import plotly.graph_objects as go

    fig = go.Figure()
    for gkey, s in summary.groupby(["scheme", *others], dropna=False, sort=True):
        g = gkey if isinstance(gkey, tuple) else (gkey,)
        s = s.sort_values(key)
        name = _label(g[0], labels) + "".join(f" · {k} = {v}" for k, v in zip(others, g[1:], strict=True))
        fig.add_trace(
            go.Scatter(
                x=s["false_alarms_per_hour"].tolist(),
                y=(1.0 - s["missed_rate"]).tolist(),
                mode="lines+markers+text",
                text=[f"{v:g}" for v in s[key]],
                textposition="top center",
                name=name,
            )
        )
    fig.update_layout(
        title={"text": f"ROC over {key} (labels: its value)", "x": 0.5},
        xaxis_title="false alarms per hour of fault-free operation",
        yaxis_title="detection rate (1 − missed)",
        yaxis_range=[-0.05, 1.05],
        height=420,
        template="plotly_white",
        margin={"l": 70, "r": 20, "t": 60, "b": 60},
    )
    return fig


def fdi_sweep_section(metrics: pd.DataFrame, grid: Sequence[str], labels: dict[str, str], config: dict[str, Any]) -> list[str]:
    """HTML parts of the FDI section (empty when the sweep has no ``fdi_*`` rows)."""
    from html import escape

    from shoal.report.html import sortable_table

    rows = fdi_rows(metrics)
    if rows.empty:
        return []
    grid = [k for k in grid if k in rows.columns]
    parts = [
        "<h2>Computed FDI against the truth</h2>",
        "<p class='small'>Pooled over agents and actuators (the <code>dof</code> column is the actuator): false alarms "
        "per hour of each agent's fault-free time after the warm-up (NaN, left out, where an agent had none: give the "
        "scenario time between the warm-up and the first onset for an ROC curve), missed detections per faulty "
        "actuator, mean |estimated − true severity| over the isolated LOE faults.</p>",
    ]
    figs = [_histogram(rows, labels)]
    for key in grid:
        others = [k for k in grid if k != key]
        figs.append(_against(pooled(rows, ["scheme", *grid]), key, others, labels))
    thr = threshold_key(grid)
    summary = pooled(rows, ["scheme", *grid])
    if thr is not None:
        figs.append(_roc(summary, thr, [k for k in grid if k != thr], labels))
    for k, fig in enumerate(figs):
        parts.append(fig.to_html(full_html=False, include_plotlyjs=False, div_id=f"sweep-fdi-{k}", config=config))
    if thr is None:
        parts.append(
            "<p class='small muted'>No ROC curve: the grid does not sweep a threshold key ("
            + ", ".join(f"<code>{escape(k)}</code>" for k in THRESHOLD_KEYS)
            + ").</p>"
        )
    cols = ["scheme", *grid, *(r[0] for r in RATES)]
    table = [
        [_label(v, labels) if c == "scheme" else v for c, v in zip(cols, r, strict=True)] for r in summary[cols].values.tolist()
    ]
    parts.append("<h4>Per scheme and grid point</h4>")
    parts.append(sortable_table(cols, table, numeric=[c != "scheme" for c in cols], table_id="sweep-fdi"))
    return parts

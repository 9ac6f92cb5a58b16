"""A run whose cases form a study over one numeric key: each metric against that key.

``comm/delay`` runs one case per link delay (``set = { "network.delay" = 0.5 }``
...); its report plots every metric's team value against the delay, one line
per scheme, above the (folded) per-case sections.  A study is recognised from
the scenario's ``[[cases]]``: at least :data:`STUDY_MIN_CASES` cases whose
values differ in exactly one key, numeric in every case.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from html import escape
from typing import Any, Final

from shoal.plots.figures import SCHEME_COLOURS
from shoal.plots.interactive import figure_html, themed
from shoal.plots.style import scheme_label
from shoal.report.data import RunDir

#: At least this many cases make a study over their differing key (fewer are a comparison).
STUDY_MIN_CASES: Final = 3


def _lookup(raw: dict[str, Any], dotted: str) -> Any:
    node: Any = raw
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(float(v))


def study_parameter(raw: dict[str, Any]) -> tuple[str, dict[str, float]] | None:
    """(key, value per case label) when the scenario's cases differ in exactly one numeric key, else None.

    A key a case does not set takes the base scenario's value.

    >>> cases = [{"label": f"{d} s", "set": {"network.delay": d, "network.model": "acoustic"}} for d in (0, 1, 2)]
    >>> study_parameter({"network": {"delay": 0.0}, "cases": cases})
    ('network.delay', {'0 s': 0.0, '1 s': 1.0, '2 s': 2.0})
    >>> study_parameter({"cases": cases[:2]}) is None  # too few cases
    True
    """
    entries = [c for c in raw.get("cases") or [] if isinstance(c, dict)]
    if len(entries) < STUDY_MIN_CASES:
        return None
    base = {k: v for k, v in raw.items() if k != "cases"}
    keys = list(dict.fromkeys(k for c in entries for k in (c.get("set") or {})))
    values = {k: [(c.get("set") or {}).get(k, _lookup(base, k)) for c in entries] for k in keys}
    differing = [k for k, vs in values.items() if len({repr(v) for v in vs}) > 1]
    if len(differing) != 1 or not all(_number(v) for v in values[differing[0]]):
        return None
    key = differing[0]
    return key, {str(c.get("label", "")): float(v) for c, v in zip(entries, values[key], strict=True)}


def _series(run_dir: RunDir, values: dict[str, float], effort_signal: str) -> dict[str, dict[str, list[float]]]:
    """header (metric, dofs pooled, unit) -> scheme -> team value per case (in ``values``' order)."""
    from shoal.report.html import team_rows

    out: dict[str, dict[str, list[float]]] = {}
    for k, case in enumerate(values):
        headers, rows = team_rows(run_dir.metrics, case, effort_signal)
        for row in rows:
            for header, v in zip(headers, row[1:], strict=True):
                line = out.setdefault(header, {}).setdefault(str(row[0]), [math.nan] * len(values))
                line[k] = float(v)
    return out


def study_figure(
    key: str, values: dict[str, float], header: str, lines: dict[str, list[float]], labels: dict[str, str]
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """One metric column (e.g. ``max_error, x & y (m)``) against ``key``: a line per scheme (data, layout)."""
    xs = list(values.values())
    cases = list(values)
    data = [
        {
            "type": "scatter",
            "mode": "lines+markers",
            "x": xs,
            "y": [v if math.isfinite(v) else None for v in ys],
            "name": labels.get(scheme, scheme_label(scheme)),
            "line": {"color": SCHEME_COLOURS.get(scheme)},
            "customdata": cases,
            "hovertemplate": f"case %{{customdata}} ({escape(key)} = %{{x:.4g}})<br>%{{y:.4g}}<extra>%{{fullData.name}}</extra>",
        }
        for scheme, ys in lines.items()
    ]
    order = sorted(range(len(xs)), key=lambda j: xs[j])
    layout = {
        "title": {"text": escape(header), "x": 0.5, "font": {"size": 13}},
        "xaxis": {
            "title": {"text": f"{escape(key)} (case labels)"},
            "tickmode": "array",
            "tickvals": [xs[j] for j in order],
            "ticktext": [escape(cases[j]) for j in order],
        },
        "yaxis": {"title": {"text": escape(header.split(", ", 1)[-1] if ", " in header else header)}, "tickformat": "~g"},
        "height": 330,
        "margin": {"l": 70, "r": 20, "t": 50, "b": 50},
        "legend": {"font": {"size": 10}},
        "hovermode": "closest",
    }
    return data, themed(layout, ["xaxis", "yaxis"])


def study_section(run_dir: RunDir, config: dict[str, Any], labels: Sequence[tuple[str, str]] = ()) -> str:
    """The study section of the report (``""`` when the cases are not a study over one key)."""
    found = study_parameter(run_dir.scenario.raw)
    if found is None:
        return ""
    key, values = found
    values = {c: v for c, v in values.items() if c in set(run_dir.case_labels())}
    if len(values) < STUDY_MIN_CASES:
        return ""
    effort_signal = run_dir.scenario.spec.metrics.effort_signal
    series = _series(run_dir, values, effort_signal)
    names = dict(labels)
    parts = [
        f"<h2 id='study'>Metrics against {escape(key)}</h2><p class='small muted'>The cases differ only in "
        f"<code>{escape(key)}</code>: each metric's team value (RMS over the agents; x and y pooled, ψ apart, as in "
        "the team tables) against it, one line per scheme. The cases' own sections follow, folded.</p><div class='grid'>"
    ]
    for k, (header, lines) in enumerate(series.items()):
        fig = study_figure(key, values, header, lines, names)
        parts.append(f'<div class="plot">{figure_html(fig[0], fig[1], f"study-{k}", config)}</div>')
    parts.append("</div>")
    return "".join(parts)

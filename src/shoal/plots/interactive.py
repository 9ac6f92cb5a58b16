"""Interactive (plotly.js) figures as plain JSON, without building plotly's Python objects.

plotly's ``graph_objects`` validate every property of every trace, which costs
about a second per report (plus a second to import them); the report only
needs the JSON that ``Plotly.newPlot`` takes.  So figures are written here as
dicts, arrays go in as float32 base64 (``{"dtype": "f4", "bdata": ...}``, the
typed-array form plotly.js >= 2.28 reads, half the size of JSON text), and
plotly.js itself is read from the installed ``plotly`` package's data without
importing the package.
"""

from __future__ import annotations

import base64
import importlib.util
import json
import math
from collections.abc import Sequence
from html import escape
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

#: Axis look of plotly's ``plotly_white`` template (the few properties the report uses).
AXIS_STYLE: Final = {"gridcolor": "#EBF0F8", "linecolor": "#EBF0F8", "zerolinecolor": "#EBF0F8", "ticks": "", "automargin": True}
#: Page-level look of ``plotly_white``.
LAYOUT_STYLE: Final = {
    "paper_bgcolor": "white",
    "plot_bgcolor": "white",
    "font": {"color": "#2a3f5f"},
    "hoverlabel": {"align": "left"},
}


def array(a: Any) -> dict[str, str]:
    """A numeric array as plotly.js' typed-array JSON (float32, base64)."""
    data = np.ascontiguousarray(np.asarray(a, dtype=np.float32))
    return {"dtype": "f4", "bdata": base64.b64encode(data.tobytes()).decode("ascii")}


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return array(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot write {type(obj).__name__} into a plotly figure")


def figure_json(data: list[dict[str, Any]], layout: dict[str, Any]) -> tuple[str, str]:
    """(data, layout) as JSON text, numpy arrays as typed arrays; ``</`` escaped for inline scripts."""

    def dump(x: Any) -> str:
        return json.dumps(x, default=_default, separators=(",", ":"), allow_nan=False, ensure_ascii=False).replace("</", "<\\/")

    return dump(data), dump(layout)


def figure_html(data: list[dict[str, Any]], layout: dict[str, Any], div_id: str, config: dict[str, Any]) -> str:
    """A ``<div>`` and the ``Plotly.newPlot`` call that draws the figure into it."""
    d, lay = figure_json(data, layout)
    cfg = json.dumps(config, separators=(",", ":"))
    height = layout.get("height")
    style = f"height:{int(height)}px; width:100%;" if height else "height:100%; width:100%;"
    ident = escape(div_id)
    return (
        f'<div id="{ident}" class="plotly-graph-div" style="{style}"></div>'
        f'<script>if (document.getElementById("{ident}")) {{ Plotly.newPlot("{ident}", {d}, {lay}, {cfg}); }}</script>'
    )


def themed(layout: dict[str, Any], axes: list[str]) -> dict[str, Any]:
    """``layout`` with the white theme applied to the named axes (``"xaxis"``, ``"yaxis2"``, ...)."""
    out = {**LAYOUT_STYLE, **layout}
    for name in axes:
        out[name] = {**AXIS_STYLE, **out.get(name, {})}
    return out


def plotly_js() -> str:
    """The text of plotly.js as the installed ``plotly`` package ships it (read, not imported)."""
    spec = importlib.util.find_spec("plotly")
    if spec is None or not spec.submodule_search_locations:  # pragma: no cover - plotly is a dependency
        raise ModuleNotFoundError("plotly is not installed (pip install plotly)")
    path = Path(next(iter(spec.submodule_search_locations))) / "package_data" / "plotly.min.js"
    return path.read_text(encoding="utf-8")


def finite_or_nan(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a`` with infinities as NaN (plotly draws NaN as a gap)."""
    out = np.asarray(a, dtype=float).copy()
    out[~np.isfinite(out)] = np.nan
    return out


#: The interactive time plots open on the start-up until this multiple of the slowest settling time ...
FOCUS_SETTLING_FACTOR: Final = 3.0
#: ... and, in a fault run, until the last fault onset or detection plus this multiple of the slowest recovery time;
FOCUS_RECOVERY_FACTOR: Final = 3.0
#: a window reaching past this fraction of the run opens on the whole run instead.
FOCUS_FULL_FRACTION: Final = 0.8


def _finite_max(values: Sequence[float]) -> float | None:
    finite = [float(v) for v in values if math.isfinite(float(v))]
    return max(finite) if finite else None


def focus_end(
    t0: float, t1: float, settling: Sequence[float], events: Sequence[float] = (), recovery: Sequence[float] = ()
) -> float | None:
    """Where an interactive time plot's initial x range ends, or None for the whole run.

    The start-up window ends at :data:`FOCUS_SETTLING_FACTOR` times the slowest
    finite ``settling`` time; each fault event (onset t_F, detection t_c) in
    ``events`` extends it to the event plus :data:`FOCUS_RECOVERY_FACTOR` times
    the slowest finite ``recovery`` time (a 0 s recovery still shows 5 % of the
    run after it).  None when no run settled, a fault run never recovered, or
    the window would cover more than :data:`FOCUS_FULL_FRACTION` of the run.

    >>> focus_end(0.0, 100.0, [2.5, 3.0, float("nan")])
    9.0
    >>> focus_end(0.0, 100.0, [3.0], events=[20.0, 25.0], recovery=[4.0])
    37.0
    >>> focus_end(0.0, 100.0, [float("nan")]) is None
    True
    """
    span = t1 - t0
    slowest = _finite_max(settling)
    if slowest is None or span <= 0:
        return None
    end = t0 + FOCUS_SETTLING_FACTOR * slowest
    inside = [e for e in events if t0 <= e <= t1]
    if inside:
        rec = _finite_max(recovery)
        if rec is None:
            return None
        end = max(end, max(inside) + max(FOCUS_RECOVERY_FACTOR * rec, 0.05 * span))
    end = max(end, t0 + 0.02 * span)
    return None if end >= t0 + FOCUS_FULL_FRACTION * span else end


def range_buttons(t0: float, end: float) -> dict[str, Any]:
    """A plotly button pair: the focused window ``[t0, end]`` (the initial range) and the whole run (autorange)."""
    return {
        "type": "buttons",
        "direction": "left",
        "x": 1.0,
        "xanchor": "right",
        "y": 1.14,
        "yanchor": "bottom",
        "showactive": True,
        "active": 0,
        "buttons": [
            {"label": f"{t0:.3g}–{end:.3g} s", "method": "relayout", "args": [{"xaxis.range": [t0, end]}]},
            {"label": "whole run", "method": "relayout", "args": [{"xaxis.autorange": True}]},
        ],
    }

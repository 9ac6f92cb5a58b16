"""Fast static figures: matplotlib's object API on the Agg canvas, fixed layouts, decimated lines.

What makes a figure slow is mostly fixed cost per axes (tick objects, text
layout) and automatic layout passes (``tight_layout`` draws the figure once
more), not the lines.  So the figures here

* never import :mod:`matplotlib.pyplot` (a :class:`~matplotlib.figure.Figure`
  saves itself through the Agg canvas);
* get their margins from fixed sizes in inches instead of ``tight_layout``;
* reuse one figure for panels of the same shape (the tick objects survive);
* draw each line with at most :data:`POINTS_PER_PIXEL` points per pixel column
  of its axes, keeping every column's minimum and maximum (min-max
  decimation), so peaks stay exactly where they are.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, Literal, cast

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

FloatArray = NDArray[np.float64]
Share = bool | Literal["none", "all", "row", "col"]

#: Resolution of the PNGs (dots per inch).
DPI: Final = 110
#: zlib level of the PNGs: 1 is several times faster than Pillow's default 6 for
#: files about a third larger (line art compresses well either way).
PNG_COMPRESS_LEVEL: Final = 1
#: Two points (a column's min and max) per pixel column of an axes.
POINTS_PER_PIXEL: Final = 2
#: At most this many intervals between ticks per axis (every tick is a handful of artists).
TICKS: Final = 4
#: matplotlib settings of every figure (applied while the figure is built and saved).
STYLE: Final[dict[str, Any]] = {
    "font.size": 8.5,
    "axes.titlesize": 9,
    "axes.labelsize": 8.5,
    "legend.fontsize": 7.5,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.0,
    "path.simplify": True,
    "axes.xmargin": 0.0,
    "axes.titley": 1.0,
}


#: The message of matplotlib's warning for a character its fonts cannot draw (silenced in :func:`style`).
MISSING_GLYPH = r"Glyph \d+ .*missing from"


@contextmanager
def style() -> Iterator[None]:
    """The figures' matplotlib settings, for building and saving a figure.

    A label the font lacks a glyph for (a case label in another script) is
    drawn as the font's missing-glyph box without matplotlib's warning (which
    names its own source files): :data:`MISSING_GLYPH`.
    """
    import warnings

    import matplotlib

    with matplotlib.rc_context(cast(Any, STYLE)), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=MISSING_GLYPH, category=UserWarning)
        yield


def grid_figure(
    rows: int,
    cols: int,
    *,
    width: float,
    row_height: float,
    left: float = 0.85,
    right: float = 0.15,
    top: float = 0.75,
    bottom: float = 0.5,
    wspace: float = 0.25,
    hspace: float = 0.12,
    sharex: Share = True,
    sharey: Share = "row",
) -> tuple[Figure, Any]:
    """A figure of ``rows x cols`` axes with fixed margins (inches) instead of ``tight_layout``.

    ``wspace`` / ``hspace`` are in inches too.  Returns the figure and a 2-D
    array of axes.
    """
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    height = top + bottom + rows * row_height
    fig = Figure(figsize=(width, height), dpi=DPI)
    axes = fig.subplots(rows, cols, sharex=sharex, sharey=sharey, squeeze=False)
    aw = (width - left - right - (cols - 1) * wspace) / cols
    for ax in np.ravel(axes):
        ax.xaxis.set_major_locator(MaxNLocator(TICKS))
        ax.yaxis.set_major_locator(MaxNLocator(TICKS))
    fig.subplots_adjust(
        left=left / width,
        right=1 - right / width,
        bottom=bottom / height,
        top=1 - top / height,
        wspace=wspace / max(aw, 1e-3),
        hspace=hspace / max(row_height - hspace, 1e-3),
    )
    return fig, axes


def axes_pixels(ax: Axes) -> int:
    """Width of ``ax`` in pixels (at least 50)."""
    fig = cast("Figure", ax.get_figure(root=True))
    w = ax.get_position().width * fig.get_figwidth() * fig.dpi
    return max(50, int(w))


def minmax_indices(y: FloatArray, columns: int) -> NDArray[np.intp]:
    """Indices of the samples of ``y`` (T,) or (T, L) to draw in ``columns`` pixel columns.

    The samples are split into ``columns`` consecutive buckets; each bucket
    keeps its minimum and maximum (of any of the L lines), plus the first and
    last sample, in time order.  Short series are returned whole.
    """
    y2 = y.reshape(y.shape[0], -1)
    n = y2.shape[0]
    if n <= POINTS_PER_PIXEL * columns or columns < 1:
        return np.arange(n)
    size = math.ceil(n / columns)
    m = n // size  # full buckets; the rest (< size samples) is one more bucket
    lo_parts, hi_parts = [], []
    for start, count, width in ((0, m, size), (m * size, 1 if n > m * size else 0, n - m * size)):
        if count == 0:
            continue
        body = y2[start : start + count * width].reshape(count, width, y2.shape[1])
        base = start + (np.arange(count) * width)[:, None]
        lo_parts.append((np.where(np.isnan(body), np.inf, body).argmin(axis=1) + base).ravel())
        hi_parts.append((np.where(np.isnan(body), -np.inf, body).argmax(axis=1) + base).ravel())
    nan_at = np.flatnonzero(np.isnan(y2).any(axis=1))  # keep gaps visible
    return np.unique(np.concatenate([[0, n - 1], *lo_parts, *hi_parts, nan_at]))


def plot_decimated(ax: Axes, t: FloatArray, y: FloatArray, **kwargs: Any) -> None:
    """``ax.plot(t, y)`` with min-max decimation to the axes' pixel width (y (T,) or (T, L))."""
    idx = minmax_indices(y, math.ceil(axes_pixels(ax) * POINTS_PER_PIXEL / 2))
    ax.plot(t[idx], y[idx], **kwargs)


def vline(ax: Axes, x: float, **kwargs: Any) -> None:
    """``ax.axvline(x)`` without its autoscale pass; call it after the axes' data is plotted.

    ``axvline`` first computes the current x limits to decide whether ``x``
    needs new ones (a full autoscale of the shared axes, per line); the line
    added here enters the data limits as ``axvline``'s does, so the limits of
    the drawing are the same wherever data was plotted before (a pending
    autoscale) or the limits were set, and x has no margin (:data:`STYLE`).
    """
    from matplotlib.lines import Line2D

    ax.add_line(Line2D([x, x], [0, 1], transform=ax.get_xaxis_transform(which="grid"), **kwargs))


def hline(ax: Axes, y: float, **kwargs: Any) -> None:
    """``ax.axhline(y)`` without its autoscale pass; plot more data on the axes after it.

    The y axis has margins, so a line inside them but outside the data would
    keep ``axhline``'s limits only if a later ``plot`` asks for a new autoscale.
    """
    from matplotlib.lines import Line2D

    ax.add_line(Line2D([0, 1], [y, y], transform=ax.get_yaxis_transform(which="grid"), **kwargs))


def clear_data(fig: Figure, axes: Any) -> None:
    """Remove the figure's legends and every line, collection, patch and text of the axes.

    Ticks, spines and labels stay, so the next panel drawn on them skips their creation.
    """
    fig.legends.clear()
    for ax in np.ravel(axes):
        for artist in [*ax.lines, *ax.collections, *ax.patches, *ax.texts]:
            artist.remove()
        if ax.get_legend() is not None:
            ax.get_legend().remove()
        ax.set_title("")
        ax.relim()


def save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as PNG (fast zlib level), atomically (its directory made if needed); return the path.

    A figure worker stopped while saving leaves no truncated PNG.
    """
    from shoal.io.atomic import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    atomic_write_bytes(path, buf.getvalue())
    return path

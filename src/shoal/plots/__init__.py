"""Publication-style figures of runs (matplotlib's Agg canvas, no display needed)."""

from shoal.plots.context import CaseContext
from shoal.plots.figures import plot_case

__all__ = ["CaseContext", "plot_case"]

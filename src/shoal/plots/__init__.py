"""Publication-style figures of runs (matplotlib, no display needed)."""

from shoal.plots.figures import plot_case

__all__ = ["plot_case"]

"""Publication-style figures of runs (matplotlib's Agg canvas, no display needed).

The names below are imported on first use, so that importing a submodule
(e.g. :mod:`shoal.plots.parallel`) does not import matplotlib.
"""

from __future__ import annotations

from typing import Any

__all__ = ["CaseContext", "plot_case"]


def __getattr__(name: str) -> Any:
    value: Any
    if name == "CaseContext":
        from shoal.plots.context import CaseContext as value
    elif name == "plot_case":
        from shoal.plots.figures import plot_case as value
    else:
        raise AttributeError(f"module 'shoal.plots' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*__all__, *(k for k in globals() if k.startswith("__"))})

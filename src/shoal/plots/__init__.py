"""Publication-style figures of runs (matplotlib's Agg canvas, no display needed).

The names below are imported on first use, so that importing a submodule
(e.g. :mod:`shoal.plots.parallel`) does not import matplotlib.
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> the module defining it (imported lazily, on first attribute access)
_LAZY = {"CaseContext": "shoal.plots.context", "plot_case": "shoal.plots.figures"}

__all__ = ["CaseContext", "plot_case"]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'shoal.plots' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*__all__, *(k for k in globals() if k.startswith("__"))})

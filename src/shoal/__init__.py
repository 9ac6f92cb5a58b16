"""shoal: cooperative control and fault recovery of fleets of heterogeneous AUVs.

The Python face of ``shoal run`` (:mod:`shoal.api`): load a scenario, change
dotted keys as ``shoal run --set`` / ``shoal sweep --grid`` do, run every case
and scheme, write the outputs.

>>> import shoal
>>> short = {"simulation.t_final": 2, "metrics.steady_window": 0.5}  # a 2 s run, its last 0.5 s for the steady state
>>> s = shoal.load("thesis/3.7.2").with_values({"controller.consensus_smoothing": 0.5, **short})
>>> res = shoal.run(s)
>>> res.ok, sorted(set(res.team["scheme"]))
(True, ['centralized', 'decentralized', 'semi_desired'])

``res.write("out/")`` writes metrics.csv, runs.csv, timeseries.nc,
scenario.toml, figures/ and report.html, as ``shoal run --out out/`` does.

Names
-----
load, run
    :func:`shoal.api.load`, :func:`shoal.api.run`.
Scenario, Results
    A validated scenario (:meth:`~shoal.api.Scenario.with_values`,
    :meth:`~shoal.api.Scenario.get`) and its runs
    (``metrics``, ``runs``, ``team``, :meth:`~shoal.api.Results.write`).
scenarios
    Names of the bundled scenarios.
set_options
    Parse ``key=value`` strings into the mapping ``with_values`` takes.

They are imported on first use, so ``import shoal`` stays fast.
"""

from __future__ import annotations

import importlib
from typing import Any

from shoal.version import __version__

#: public name -> the module defining it (imported lazily, on first attribute access)
_LAZY = {
    "load": "shoal.api",
    "run": "shoal.api",
    "scenarios": "shoal.api",
    "set_options": "shoal.api",
    "Scenario": "shoal.api",
    "Results": "shoal.api",
    "OutputError": "shoal.api",
    "ShoalError": "shoal.errors",
    "ScenarioError": "shoal.errors",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    # importlib (not an import statement) keeps the import-layer graph clean: modules of the lower
    # layers read ``shoal.__version__`` and must not appear to depend on shoal.api.
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'shoal' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*__all__, *(k for k in globals() if k.startswith("__"))})

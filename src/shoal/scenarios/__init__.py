"""Scenarios: the TOML schema, the loader and the builder; the thesis experiments ship as data."""

from shoal.scenarios.build import BuiltRun, build_runs
from shoal.scenarios.loader import LoadedScenario, bundled_names, load_raw, load_scenario

__all__ = ["BuiltRun", "LoadedScenario", "build_runs", "bundled_names", "load_raw", "load_scenario"]

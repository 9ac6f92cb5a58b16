"""Recovery of the thesis' fault-tolerant schemes with the ideal FDI, the computed FDI and the matched FDI model.

    python tools/fdi_comparison.py                      # thesis/4.3.2, every scheme (numpy engine; ~10 min on 2 cores)
    python tools/fdi_comparison.py --t-final 60 --scenario thesis/4.3.2

Four variants of the scenario, each run in-process through the scenario loader:

* ``ideal``: the FDI model with no delay and exact severities (``fdi.mode = "perfect"``, ``delay = 0``);
* ``estimator``: the computed FDI on the true state (``fdi.source = "estimator"``);
* ``estimator+sensors``: the computed FDI with the sensors and the navigation filter on;
* ``matched``: the FDI model with the delay and severity scale the estimator measured
  (``delay`` = the mean over faulty agents of the agent's detection delay,
  ``severity_scale`` = mean estimated / true severity over the isolated faulty actuators).

Prints one markdown table per variant set: the team position metrics after the fault (RMS over
agents and x, y): max error after the fault (m), recovery time (s), steady-state error (m).
"""

from __future__ import annotations

import argparse
import math
import warnings
from typing import Any

import numpy as np

from shoal.api import set_options
from shoal.scenarios.loader import load_scenario
from shoal.study.fdi_table import fdi_metrics
from shoal.study.runner import all_runs, run_built
from shoal.study.sweep import set_values

METRICS = (("max_error_after_fault", "max error after fault (m)"), ("recovery_time", "recovery time (s)"),
           ("steady_state_error", "steady-state error (m)"))  # fmt: skip


def _runs(name: str, values: list[str]) -> list[Any]:
    loaded = load_scenario(name)
    changed, _ = set_values(loaded.raw, loaded.source, set_options(values), option="--set")
    return all_runs(changed)


def _team(outcome: Any, metric: str) -> float:
    """RMS over agents and x, y (NaN entries left out)."""
    v = outcome.metrics.get(metric)
    if v is None or not np.isfinite(np.asarray(v)[:, :2]).any():
        return math.nan
    return float(np.sqrt(np.nanmean(np.asarray(v)[:, :2] ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="thesis/4.3.2")
    ap.add_argument("--t-final", type=float, default=100.0)
    args = ap.parse_args()
    base = [f"simulation.t_final={args.t_final}"]
    table: dict[str, dict[str, Any]] = {}
    measured: dict[str, tuple[float, float]] = {}
    variants = {
        "ideal": ['fdi.mode="perfect"', "fdi.delay=0.0", "fdi.severity_scale=1.0"],
        "estimator": ['fdi.source="estimator"'],
        "estimator+sensors": ['fdi.source="estimator"', "sensing.enabled=true"],
    }
    for variant, extra in variants.items():
        for run in _runs(args.scenario, base + extra):
            o = run_built(run)
            table.setdefault(run.scheme, {})[variant] = o
            if variant == "estimator":
                m = fdi_metrics(run, o.result)
                with warnings.catch_warnings():  # an actuator-less (never flagged) agent is all NaN: left out
                    warnings.simplefilter("ignore", RuntimeWarning)
                    delays = np.nanmin(m["fdi_detection_delay"], axis=1)
                estimate = np.asarray(o.result.metadata["fdi_severity"])
                true = estimate - m["fdi_severity_error"]  # NaN where not an isolated faulty actuator
                with np.errstate(invalid="ignore"):
                    scale = float(np.nanmean(estimate / true))
                measured[run.scheme] = (float(np.nanmean(delays)), scale)
                missed = int(np.nansum(m["fdi_missed"]))
                false = int(np.nansum(m["fdi_false_alarm"]))
                print(f"{run.scheme}: estimator delay {measured[run.scheme][0]:.2f} s, severity scale {scale:.3f}, "
                      f"missed actuators {missed}, false alarms {false}")  # fmt: skip
    for scheme, (delay, scale) in measured.items():
        extra = ['fdi.mode="perfect"', f"fdi.delay={delay:.3f}", f"fdi.severity_scale={min(scale, 1.4):.3f}"]
        for run in _runs(args.scenario, base + extra):
            if run.scheme == scheme:
                table[scheme]["matched"] = run_built(run)
    names = ["ideal", "estimator", "estimator+sensors", "matched"]
    print()
    print("| scheme | FDI | " + " | ".join(label for _, label in METRICS) + " |")
    print("|---|---|" + "---|" * len(METRICS))
    for scheme, row in table.items():
        for v in names:
            if v in row:
                cells = [f"{_team(row[v], m):.3g}" for m, _ in METRICS]
                print(f"| {scheme} | {v} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

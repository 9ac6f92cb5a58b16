"""The computed FDI against the truth, as sweep metrics (:func:`fdi_metrics`).

The ``fdi.csv`` table, its columns and the decisions it reads are the outputs'
(:mod:`shoal.io.fdi_table`, which reads what each result carries); the functions here
take the built runs and read their blocks' own records (``shoal run`` holds them).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from shoal.faults.actuator import FaultyActuators
from shoal.io import fdi_table as _table
from shoal.io.events import FaultEvent, ReportEvent
from shoal.io.fdi_table import (
    FDI_COLUMNS,
    FDI_METRICS,
    FDI_UNITS,
    Decisions,
    estimator_decisions,
    model_decisions,
    true_faults,
)

__all__ = [
    "FDI_COLUMNS",
    "FDI_METRICS",
    "FDI_UNITS",
    "Decisions",
    "detection_lines",
    "estimator_decisions",
    "fdi_metrics",
    "fdi_rows",
    "model_decisions",
    "run_faults",
    "true_faults",
    "wants_fdi_table",
]


def run_faults(run: Any) -> tuple[FaultEvent, ...]:
    """The faults of a built run's plant (its actuator stage's own records)."""
    actuator = run.problem.actuator
    return tuple(FaultEvent.of(r) for r in actuator.fault_events()) if isinstance(actuator, FaultyActuators) else ()


def fdi_rows(runs: Sequence[Any], outcomes: Sequence[Any]) -> list[dict[str, Any]]:
    """The rows of ``fdi.csv`` for finished runs (``runs[k]`` built ``outcomes[k]``), from the built runs' blocks."""
    rows: list[dict[str, Any]] = []
    for run, outcome in zip(runs, outcomes, strict=False):
        reports = None if run.fdi is None else tuple(ReportEvent.of(r) for r in run.fdi.report_events())
        n = run.problem.plant.fleet.n_agents
        rows += _table.run_fdi_rows(run.case, run.scheme, run_faults(run), reports, outcome.result.metadata, n)
    return rows


def wants_fdi_table(runs: Sequence[Any]) -> bool:
    """True when any run has faults or runs the computed FDI (then ``shoal run`` writes ``fdi.csv``)."""
    for run in runs:
        if run_faults(run):
            return True
        onboard = run.problem.onboard
        if onboard is not None and onboard.estimator is not None:
            return True
    return False


def detection_lines(run: Any, outcome: Any) -> list[str]:
    """One console line per detection of a finished run."""
    name = f"case {run.case} · {run.label}" if run.case else run.label
    return _table.detection_lines_of(name, fdi_rows([run], [outcome]))


def fdi_metrics(run: Any, result: Any) -> dict[str, Any]:
    """The computed FDI against the truth of one run, each (N, 3) (agent, actuator); empty without the estimator.

    * ``fdi_detection_delay``: isolation time minus onset, faulty actuators that were isolated (else NaN);
    * ``fdi_missed``: 1 for a faulty actuator not isolated by the end, 0 if isolated, NaN if healthy;
    * ``fdi_false_alarm``: 1 for an actuator isolated with no fault on it or before its onset, else 0;
    * ``fdi_false_alarms_per_hour``: ``fdi_false_alarm`` per hour of the agent's fault-free operation
      (from the end of the FDI's warm-up to its first fault onset or the end of the run; NaN if none);
    * ``fdi_severity_error``: estimated minus true severity, isolated LOE and float faults (else NaN).
    """
    import numpy as np

    dec = estimator_decisions(result.metadata)
    if dec is None or result.t.size == 0:
        return {}
    n = run.problem.plant.fleet.n_agents
    truth = true_faults(run_faults(run))
    iso = np.asarray(dec.isolated_at, dtype=float).reshape(n, 3)
    sev = np.asarray(dec.severity, dtype=float).reshape(n, 3)
    onset = np.full((n, 3), np.nan)
    true_sev = np.full((n, 3), np.nan)
    for (agent, j), (t_f, s) in truth.items():
        onset[agent - 1, j] = t_f
        true_sev[agent - 1, j] = np.nan if s is None else s
    faulty = np.isfinite(onset)
    found = np.isfinite(iso)
    early = found & faulty & (iso < onset)
    delay = np.where(faulty & found & ~early, iso - onset, np.nan)
    missed = np.where(faulty, (~found | early).astype(float), np.nan)
    false_alarm = ((found & ~faulty) | early).astype(float)
    t0, t_end = float(result.t[0]), float(result.t[-1])
    warmup = float(run.problem.onboard.estimator.fdi.warmup) if run.problem.onboard is not None else 0.0
    first = np.where(faulty.any(axis=1), np.nanmin(np.where(faulty, onset, np.inf), axis=1), t_end)
    hours = np.maximum(first - (t0 + warmup), 0.0) / 3600.0
    with np.errstate(invalid="ignore", divide="ignore"):
        per_hour = np.where(hours[:, None] > 0, false_alarm / hours[:, None], np.nan)
    severity_error = np.where(faulty & found & ~early, sev - true_sev, np.nan)
    return {
        "fdi_detection_delay": delay,
        "fdi_missed": missed,
        "fdi_false_alarm": false_alarm,
        "fdi_false_alarms_per_hour": per_hour,
        "fdi_severity_error": severity_error,
    }

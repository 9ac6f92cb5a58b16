"""Long-format tables of metrics (the ``metrics.csv`` layout)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from shoal.metrics.definitions import team_rms
from shoal.sim.result import DOF_EARTH
from shoal.study.runner import RunOutcome

METRICS_COLUMNS = ("case", "scheme", "agent", "dof", "metric", "value")


def metrics_rows(outcomes: Sequence[RunOutcome]) -> list[dict[str, Any]]:
    """Rows ``case, scheme, agent, dof, metric, value``.

    ``agent`` is 1-based, or ``team`` for the RMS over agents of each dof (as
    the thesis' team-level tables; NaN entries, e.g. an error that never
    settles, are left out of the RMS).  Diverged runs contribute no rows:
    their status is in ``runs.csv``.
    """
    rows: list[dict[str, Any]] = []
    for o in outcomes:
        if not o.ok:
            continue
        for metric, values in o.metrics.items():
            n = values.shape[0]
            for a in range(n):
                for d, dof in enumerate(DOF_EARTH):
                    rows.append(
                        {
                            "case": o.case,
                            "scheme": o.scheme,
                            "agent": str(a + 1),
                            "dof": dof,
                            "metric": metric,
                            "value": float(values[a, d]),
                        }
                    )
            team = team_rms(values, axis=0)
            for d, dof in enumerate(DOF_EARTH):
                rows.append(
                    {"case": o.case, "scheme": o.scheme, "agent": "team", "dof": dof, "metric": metric, "value": float(team[d])}
                )
    return rows


def run_rows(outcomes: Sequence[RunOutcome]) -> list[dict[str, Any]]:
    """One row per run: status, divergence time, wall time."""
    return [
        {
            "case": o.case,
            "scheme": o.scheme,
            "label": o.label,
            "status": o.result.status,
            "t_diverged": "" if o.result.t_diverged is None else f"{o.result.t_diverged:.4f}",
            "message": o.result.message,
            "wall_s": f"{o.elapsed:.3f}",
        }
        for o in outcomes
    ]


def team_table(outcomes: Sequence[RunOutcome]) -> list[dict[str, Any]]:
    """Team RMS over agents *and* dofs, per (case, scheme, metric): the thesis' team tables."""
    out = []
    for o in outcomes:
        if not o.ok:
            continue
        row: dict[str, Any] = {"case": o.case, "scheme": o.scheme, "label": o.label}
        for metric, values in o.metrics.items():
            row[metric] = float(team_rms(values.reshape(-1), axis=0)) if np.isfinite(values).any() else float("nan")
        out.append(row)
    return out

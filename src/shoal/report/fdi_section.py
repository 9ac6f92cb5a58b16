"""The FDI section of ``report.html``: what the FDI decided against the truth, and the recovery it led to.

Read from the run directory's ``fdi.csv`` (:mod:`shoal.io.fdi_table`: one row per case,
scheme, agent and actuator with a true fault or a decision) and ``metrics.csv`` (the
recovery metrics of the faulty agents).  Present when ``shoal run`` wrote ``fdi.csv``: the
run has faults or the computed FDI (``fdi.source = "estimator"``).
"""

from __future__ import annotations

import csv
import math
from typing import Any

from shoal.report.data import RunDir, pivot_first
from shoal.report.html import sortable_table

#: The recovery metrics shown per faulty agent (``metrics.csv`` names).
RECOVERY_METRICS = ("recovery_time", "max_error_after_fault", "max_abs_control_effort_after_fault")


def _float(text: str) -> float:
    """A ``fdi.csv`` cell as a float (an empty cell: NaN)."""
    try:
        return float(text)
    except ValueError:
        return math.nan


def read_fdi_rows(run_dir: RunDir) -> list[dict[str, str]]:
    """The rows of the run directory's ``fdi.csv`` (empty when there is none)."""
    path = run_dir.path / "fdi.csv"
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _diff(a: float, b: float) -> float:
    return a - b if math.isfinite(a) and math.isfinite(b) else math.nan


def decision_rows(rows: list[dict[str, str]], case: str) -> list[list[Any]]:
    """Per scheme, agent and actuator: onset, detection, delay, true and estimated severity, and the verdict."""
    out: list[list[Any]] = []
    for r in rows:
        if r["case"] != case:
            continue
        onset, det, iso = _float(r["fault_onset"]), _float(r["detected_at"]), _float(r["isolated_at"])
        true_s, est_s = _float(r["true_severity"]), _float(r["estimated_severity"])
        if math.isfinite(onset):
            verdict = "missed" if not math.isfinite(iso) else ("early (false alarm)" if iso < onset else "detected")
        else:
            verdict = "false alarm" if math.isfinite(iso) or math.isfinite(det) else "—"
        out.append(
            [r["scheme"], int(r["agent"]), r["actuator"], onset, det, _diff(det, onset), iso, _diff(iso, onset),
             true_s, est_s, _diff(est_s, true_s), verdict]
        )  # fmt: skip
    return out


def recovery_rows(run_dir: RunDir, case: str, agents: set[int]) -> list[list[Any]]:
    """Per scheme and faulty agent: each recovery metric, x / y / ψ (``metrics.csv``)."""
    wanted = {str(a) for a in agents}
    keys, cells = pivot_first(
        [r for r in run_dir.metrics if r.case == case and r.metric in RECOVERY_METRICS and r.agent in wanted],
        ("scheme", "agent"),
        ("metric", "dof"),
    )
    out: list[list[Any]] = []
    for scheme, agent in keys:
        row: list[Any] = [scheme, int(agent)]
        for m in RECOVERY_METRICS:
            for d in ("x", "y", "psi"):
                row.append(cells[(scheme, agent)].get((m, d), math.nan))
        out.append(row)
    return out


def fdi_section(run_dir: RunDir, case: str) -> str:
    """HTML of the FDI section of one case; empty when the run directory has no ``fdi.csv`` rows for it."""
    rows = read_fdi_rows(run_dir)
    decisions = decision_rows(rows, case)
    if not decisions:
        return ""
    info = run_dir.cases.get(case)
    spec = info.spec if info is not None else run_dir.scenario.spec
    source = str(getattr(spec.fdi, "source", "model"))
    what = (
        'the computed FDI (<code>fdi.source = "estimator"</code>): detection and isolation times are the '
        "estimator's first flags, the estimated severity its last estimate"
        if source == "estimator"
        else 'the FDI model (<code>fdi.source = "model"</code>): what the controller is told, at the times the scenario sets'
    )
    parts = [
        "<h3>FDI: decisions against the truth</h3>",
        f"<p class='small'>From <code>fdi.csv</code>, {what}. Delays are counted from the fault onset t_F; "
        "severity error = estimated − true.</p>",
        sortable_table(
            ("scheme", "agent", "actuator", "onset t_F (s)", "detected (s)", "detected − t_F (s)", "isolated (s)",
             "isolated − t_F (s)", "true severity", "estimated severity", "severity error", "verdict"),
            decisions,
            numeric=(False, True, False, True, True, True, True, True, True, True, True, False),
            table_id=f"fdi-{case}",
        ),
    ]  # fmt: skip
    faulty = {int(r[1]) for r in decisions if math.isfinite(float(r[3]))}
    rec = recovery_rows(run_dir, case, faulty)
    if rec:
        heads = [f"{m} {d}" for m in RECOVERY_METRICS for d in ("x", "y", "ψ")]
        parts.append(
            "<h4>Recovery of the faulty agents</h4><p class='small muted'>From <code>metrics.csv</code>; the recovery "
            "time counts from the detection (the FDI model's t_c, or the estimator's flag of that agent).</p>"
        )
        parts.append(
            sortable_table(
                ("scheme", "agent", *heads), rec, numeric=(False, True, *([True] * len(heads))), table_id=f"recovery-{case}"
            )
        )
    return "".join(parts)

"""``fdi.csv``: per run, agent and actuator, the true fault against what the FDI decided.

One row per (case, scheme, agent, actuator) that has a true fault or an FDI decision.
``detected_at`` is the agent's detection time, ``isolated_at`` the actuator's;
``estimated_severity`` the severity the controller was given at the end of the run (the
FDI model's value for ``fdi.source = "model"``, the estimator's last estimate for
``"estimator"``).  Empty cells: no fault, or not detected.  A row with a detection and no
fault is a false alarm; a fault with no detection a missed one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from shoal.faults.actuator import ACTUATOR_NAMES

FDI_COLUMNS = (
    "case",
    "scheme",
    "agent",
    "actuator",
    "fault_onset",
    "true_severity",
    "detected_at",
    "isolated_at",
    "estimated_severity",
)


@dataclass(frozen=True)
class Decisions:
    """What an FDI decided in one run: per agent (N,) and per actuator (N, 3); NaN where nothing."""

    detected_at: list[float]
    isolated_at: list[list[float]]
    severity: list[list[float]]


def _num(v: float | None) -> float | str:
    return "" if v is None or (isinstance(v, float) and math.isnan(v)) else round(float(v), 9)


def true_faults(actuator: Any) -> dict[tuple[int, int], tuple[float, float | None]]:
    """``{(agent, actuator): (onset, severity)}`` of a fault stage (1-based agent, 0-based actuator).

    Severity: the LOE's (a time-varying LOE: None), 1 for a float, None for lock-in-place and hard-over.
    """
    out: dict[tuple[int, int], tuple[float, float | None]] = {}
    for f in getattr(actuator, "faults", ()):
        if f.kind == "loe":
            sev: float | None = None if f.effectiveness is not None else float(f.severity)
        elif f.kind == "float":
            sev = 1.0
        else:
            sev = None
        for a in f.actuators:
            key = (int(f.agent), int(a))
            if key not in out or f.onset < out[key][0]:
                out[key] = (float(f.onset), sev)
    return out


def model_decisions(fdi: Any, n: int) -> Decisions:
    """The FDI model's reports as :class:`Decisions` (an actuator is isolated when its estimate is > 0)."""
    nan = float("nan")
    det = [nan] * n
    iso = [[nan] * 3 for _ in range(n)]
    sev = [[nan] * 3 for _ in range(n)]
    for r in getattr(fdi, "reports", ()):
        i = r.agent - 1
        det[i] = float(r.detected_at)
        for j in range(3):
            if r.severity[j] > 0:
                iso[i][j] = float(r.detected_at)
                sev[i][j] = float(r.severity[j])
    return Decisions(det, iso, sev)


def estimator_decisions(metadata: dict[str, Any]) -> Decisions | None:
    """The computed FDI's decisions from a result's metadata (None if it did not run)."""
    if metadata.get("fdi_source") != "estimator":
        return None
    iso = metadata["fdi_isolated_at"]
    sev = [
        [s if not math.isnan(t) else float("nan") for s, t in zip(row_s, row_t, strict=True)]
        for row_s, row_t in zip(metadata["fdi_severity"], iso, strict=True)
    ]
    return Decisions(list(metadata["fdi_detected_at"]), iso, sev)


def fdi_rows(runs: Sequence[Any], outcomes: Sequence[Any]) -> list[dict[str, Any]]:
    """The rows of ``fdi.csv`` for finished runs (``runs[k]`` built ``outcomes[k]``)."""
    rows: list[dict[str, Any]] = []
    for run, outcome in zip(runs, outcomes, strict=False):
        n = run.problem.plant.fleet.n_agents
        truth = true_faults(run.problem.actuator)
        dec = estimator_decisions(outcome.result.metadata)
        if dec is None:
            dec = model_decisions(run.fdi, n) if run.fdi is not None else Decisions([float("nan")] * n, [], [])
        keys = set(truth)
        for i, row in enumerate(dec.isolated_at):
            keys.update((i + 1, j) for j, t in enumerate(row) if not math.isnan(t))
        for agent, j in sorted(keys):
            onset, sev = truth.get((agent, j), (None, None))
            iso = dec.isolated_at[agent - 1][j] if dec.isolated_at else None
            est = dec.severity[agent - 1][j] if dec.severity else None
            rows.append(
                {
                    "case": run.case,
                    "scheme": run.scheme,
                    "agent": agent,
                    "actuator": ACTUATOR_NAMES[j],
                    "fault_onset": _num(onset),
                    "true_severity": _num(sev),
                    "detected_at": _num(dec.detected_at[agent - 1]),
                    "isolated_at": _num(iso),
                    "estimated_severity": _num(est),
                }
            )
    return rows


def wants_fdi_table(runs: Sequence[Any]) -> bool:
    """True when any run has faults or runs the computed FDI (then ``shoal run`` writes ``fdi.csv``)."""
    for run in runs:
        if getattr(run.problem.actuator, "faults", ()):
            return True
        onboard = run.problem.onboard
        if onboard is not None and onboard.estimator is not None:
            return True
    return False


def detection_lines(run: Any, outcome: Any) -> list[str]:
    """One console line per detection of a finished run."""
    lines = []
    for r in fdi_rows([run], [outcome]):
        if r["isolated_at"] == "":
            continue
        name = f"case {run.case} · {run.label}" if run.case else run.label
        what = f"agent {r['agent']} {r['actuator']}"
        if r["fault_onset"] == "":
            lines.append(f"fdi: {name}: {what} flagged at {r['isolated_at']:.2f} s with no fault (false alarm)")
            continue
        delay = r["isolated_at"] - r["fault_onset"]
        sev = "" if r["estimated_severity"] == "" else f", severity {r['estimated_severity']:.2f}"
        true = "" if r["true_severity"] == "" else f" (true {r['true_severity']:.2f})"
        lines.append(f"fdi: {name}: {what} isolated at {r['isolated_at']:.2f} s, {delay:.2f} s after onset{sev}{true}")
    return lines


#: Sweep metrics of the computed FDI, per agent and actuator (the dof axis is surge, sway, yaw).
FDI_METRICS = (
    "fdi_detection_delay",
    "fdi_missed",
    "fdi_false_alarm",
    "fdi_false_alarms_per_hour",
    "fdi_severity_error",
)
#: Their units.
FDI_UNITS = {
    "fdi_detection_delay": "s",
    "fdi_missed": "1",
    "fdi_false_alarm": "1",
    "fdi_false_alarms_per_hour": "1/h",
    "fdi_severity_error": "1",
}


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
    truth = true_faults(run.problem.actuator)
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

"""Compare shoal's metrics with the numbers published in the thesis.

``thesis_tables.csv`` (next to this module) holds every number of the result
tables that the text copy contains, one row each, keyed like ``metrics.csv``
(``scenario, case, scheme, agent, dof, metric``), with the transcriber's
note where a cell was garbled or looks wrong.  Team rows (``agent = team``,
``dof = all``) are the thesis' team-level values: the RMS over agents *and*
dofs of the per-agent table.

Counted the thesis' way (checked on its own numbers, see
``team_cells``): a chapter-4 team row is the RMS over the cells its per-agent
table prints -- all agents for the maximum error after t_f (Table 4.10 from
Tables 4.12-4.17), the faulty agents only for the recovery time, whose "~0"
cells the tables leave blank (Table 4.11: case 1 is 1.50946 = RMS of the nine
printed cells; over all 18 cells it would be 1.067).  shoal's team value is
the RMS over the same cells, leaving out its own "~0" recovery cells (at most
``ABS_FLOOR["recovery_time"]``).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from importlib import resources

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ScenarioError
from shoal.metrics.definitions import team_rms
from shoal.sim.result import DOF_EARTH
from shoal.study.runner import RunOutcome

FloatArray = NDArray[np.float64]

#: Relative tolerance under which a number "matches", per kind of metric.  The
#: steady-state errors are the calibration target (5 %, the project's goal);
#: transient quantities depend on details the thesis does not state.
TOLERANCE = {
    "steady_state_error": 0.05,
    "max_error": 0.10,
    "max_error_after_fault": 0.10,
    "settling_time": 0.15,
    "recovery_time": 0.15,
    "max_abs_control_effort": 0.15,
    "max_abs_control_effort_after_fault": 0.15,
    "max_detection_delay": 0.15,
}
#: Below this absolute value two numbers are "equal" whatever their ratio
#: (steady-state psi errors of 1e-9 vs 1e-6 rad are both zero in practice).
ABS_FLOOR = {"steady_state_error": 1e-3, "recovery_time": 0.05, "max_error_after_fault": 1e-3}


@dataclass(frozen=True)
class ThesisValue:
    """One published number."""

    table: str
    scenario: str
    case: str
    scheme: str
    agent: str
    dof: str
    metric: str
    value: float
    note: str


@dataclass(frozen=True)
class ComparisonRow:
    """One comparison: the ``comparison.csv`` layout."""

    table: str
    row: str
    column: str
    thesis: float
    shoal: float
    rel_diff: float
    status: str
    note: str


TABLE_COLUMNS = ("table", "scenario", "case", "scheme", "agent", "dof", "metric", "value", "note")


def read_tables(text: str, source: str = "thesis_tables.csv") -> list[ThesisValue]:
    """Published numbers from CSV text in the ``thesis_tables.csv`` layout (any paper's tables)."""
    rows = list(csv.DictReader(text.splitlines()))
    if rows and set(TABLE_COLUMNS) - set(rows[0]):
        missing = ", ".join(sorted(set(TABLE_COLUMNS) - set(rows[0])))
        raise ScenarioError(f"missing column(s) {missing}; the header is {','.join(TABLE_COLUMNS)}", source=source)
    out = []
    for k, r in enumerate(rows, start=2):
        try:
            value = float(r["value"])
        except (TypeError, ValueError):
            raise ScenarioError(f"line {k}: value {r['value']!r} is not a number", source=source) from None
        keys = (r["table"], r["scenario"], r["case"], r["scheme"], r["agent"], r["dof"], r["metric"])
        out.append(ThesisValue(*keys, value, r["note"]))
    return out


def load_thesis_tables() -> list[ThesisValue]:
    """Every transcribed number of the thesis' result tables."""
    text = resources.files("shoal.reproduce").joinpath("thesis_tables.csv").read_text(encoding="utf-8")
    return read_tables(text)


#: Chapters whose team rows are the RMS over the cells the per-agent tables print (module docstring).
LISTED_CELL_CHAPTERS = ("4",)

Cells = dict[tuple[str, str, str, str], list[tuple[int, int]]]


def team_cells(values: Iterable[ThesisValue]) -> Cells:
    """(scenario, case, scheme, metric) -> the (agent index, dof index) cells its per-agent tables print."""
    out: Cells = {}
    for v in values:
        if v.agent == "team" or v.dof not in DOF_EARTH or v.table.split(".")[0] not in LISTED_CELL_CHAPTERS:
            continue
        out.setdefault((v.scenario, v.case, v.scheme, v.metric), []).append((int(v.agent) - 1, DOF_EARTH.index(v.dof)))
    return out


def _listed_team(values: FloatArray, cells: list[tuple[int, int]], metric: str) -> float:
    sel = np.array([values[a, d] for a, d in cells if a < values.shape[0]], dtype=float)
    if metric == "recovery_time":
        sel = sel[~(np.abs(sel) <= ABS_FLOOR["recovery_time"])]  # the thesis prints no "~0" cells
    return float(team_rms(sel, axis=0)) if sel.size else math.nan


def _shoal_value(outcome: RunOutcome, agent: str, dof: str, metric: str, cells: list[tuple[int, int]] | None = None) -> float:
    values = outcome.metrics.get(metric)
    if values is None:
        return math.nan
    if agent == "team" and dof == "all" and cells:
        return _listed_team(values, cells, metric)
    if agent == "team":
        if dof == "all":
            return float(team_rms(values.reshape(-1), axis=0))
        return float(team_rms(values[:, DOF_EARTH.index(dof)], axis=0))
    a = int(agent) - 1
    if a >= values.shape[0]:
        return math.nan
    if dof == "all":
        return float(team_rms(values[a], axis=0))
    return float(values[a, DOF_EARTH.index(dof)])


def _status(thesis: float, ours: float, metric: str, note: str) -> tuple[float, str, str]:
    if not math.isfinite(ours):
        return math.nan, "not_comparable", (note + "; " if note else "") + "shoal has no value (run diverged or metric undefined)"
    if not math.isfinite(thesis):
        return math.nan, "not_comparable", note
    floor = ABS_FLOOR.get(metric, 0.0)
    if abs(thesis) <= floor and abs(ours) <= floor:
        return 0.0, "match", (note + "; " if note else "") + f"both below {floor:g}"
    denom = abs(thesis) if thesis != 0 else max(abs(ours), 1e-300)
    rel = (ours - thesis) / denom
    status = "match" if abs(rel) <= TOLERANCE.get(metric, 0.10) else "differs"
    return float(rel), status, note


def compare_scenario(
    values: Iterable[ThesisValue], outcomes: Sequence[RunOutcome], reference: Iterable[ThesisValue] | None = None
) -> list[ComparisonRow]:
    """Compare the published values of one scenario with its shoal outcomes.

    ``reference``: every published value (default: ``values``), from which the
    cells a team row counts are taken when only some tables are compared.
    """
    by_key = {(o.case, o.scheme): o for o in outcomes}
    values = list(values)
    cells = team_cells(values if reference is None else reference)
    out: list[ComparisonRow] = []
    for v in values:
        o = by_key.get((v.case, v.scheme))
        row = f"case {v.case} agent {v.agent} {v.dof}" if v.case else f"agent {v.agent} {v.dof}"
        column = f"{v.scheme} {v.metric}"
        if o is None:
            out.append(ComparisonRow(v.table, row, column, v.value, math.nan, math.nan, "not_comparable", "no such run in shoal"))
            continue
        listed = cells.get((v.scenario, v.case, v.scheme, v.metric)) if v.table.split(".")[0] in LISTED_CELL_CHAPTERS else None
        ours = _shoal_value(o, v.agent, v.dof, v.metric, listed)
        rel, status, note = _status(v.value, ours, v.metric, v.note)
        out.append(ComparisonRow(v.table, row, column, v.value, ours, rel, status, note))
    return out


def summarize(rows: Sequence[ComparisonRow]) -> list[dict[str, object]]:
    """Per table and metric: how many numbers match, differ, are not comparable."""
    keys = sorted({(r.table, r.column.split(" ", 1)[1]) for r in rows}, key=lambda k: ([int(x) for x in k[0].split(".")], k[1]))
    out: list[dict[str, object]] = []
    for table, metric in keys:
        sel = [r for r in rows if r.table == table and r.column.endswith(metric)]
        rels = np.array([abs(r.rel_diff) for r in sel if math.isfinite(r.rel_diff)])
        out.append(
            {
                "table": table,
                "metric": metric,
                "numbers": len(sel),
                "match": sum(r.status == "match" for r in sel),
                "differs": sum(r.status == "differs" for r in sel),
                "not_comparable": sum(r.status == "not_comparable" for r in sel),
                "median_abs_rel_diff": float(np.median(rels)) if rels.size else math.nan,
            }
        )
    return out

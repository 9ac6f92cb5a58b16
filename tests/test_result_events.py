"""A run's results carry their faults, FDI reports, limits and graph as plain data; the outputs read only them.

The records are made when the scenario is built (``shoal.scenarios.build.run_records``, from the
faults' and the FDI model's own ``fault_events`` / ``report_events``) and every engine copies them
into ``Result.metadata``; the figures (``CaseContext``) and ``fdi.csv`` read them there.  The last
tests check the layering these records make possible: the outputs import no study and no block,
and building a scenario imports no engine.
"""

from __future__ import annotations

import ast
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shoal.io import events as ev
from shoal.io.fdi_table import FDI_COLUMNS, fdi_rows, wants_fdi_table
from shoal.plots.context import CaseContext
from shoal.scenarios.loader import LoadedScenario, load_raw
from shoal.study.runner import all_runs, run_built

_MIXED: dict[str, Any] = {
    "scenario": {"name": "test/mixed-faults"},
    "simulation": {"t_final": 22.0, "dt": 0.05, "engine": "numpy"},
    "metrics": {"steady_window": 5.0},
    "fleet": {
        "vehicles": ["cybership2", "cybership2"],
        "initial_eta": [[0.0, 0.0, 0.0], [-1.0, 0.5, 0.0]],
        "initial_nu": [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
    },
    "uncertainty": {"model": "thesis"},
    "graph": {"edges": [[1, 2]], "pinned": [1]},
    "formation": {"shape": "offsets", "offsets": [[0.0, 0.0], [-1.0, 0.0]]},
    "reference": {"x": "2*sin(t/6)", "y": "t/4", "psi": "0.3*sin(t/10)"},
    "controller": {"lambda1": 1.8, "lambda2": 2.9},
    "fault_model": {"limits": [[-20.0, 20.0], [-20.0, 20.0], [-5.0, 5.0]]},
    "faults": [
        {"agent": 1, "actuator": ["surge", "yaw"], "kind": "loe", "effectiveness": "0.6 + 0.3*cos(t/3)",
         "min_effectiveness": 0.5, "onset": 10.0},
        {"agent": 2, "actuator": "sway", "kind": "lock", "onset": 12.0},
        {"agent": 1, "actuator": "sway", "kind": "float", "onset": 15.0},
        {"agent": 2, "actuator": "surge", "kind": "loe", "severity": 0.4, "onset": 18.0},
    ],
    "fdi": {"mode": "reports", "reports": [{"agent": 1, "detected_at": 11.5, "severity": [0.4, 0.0, 0.3]},
                                           {"agent": 2, "detected_at": 19.0, "severity": 0.4}]},
    "ftc": {"enabled": True},
    "schemes": [{"id": "decentralized", "label": "DSC"}],
    "cases": [{"label": "ftc", "set": {"ftc.enabled": True}}, {"label": "no ftc", "set": {"ftc.enabled": False}}],
}  # fmt: skip


@pytest.fixture(scope="module")
def mixed() -> LoadedScenario:
    return load_raw(json.loads(json.dumps(_MIXED)), "mixed.toml")


def test_the_built_problem_records_its_faults_reports_limits_and_graph_as_plain_data(mixed: LoadedScenario) -> None:
    run = all_runs(mixed)[0]
    meta = run.problem.metadata
    json.dumps({k: meta[k] for k in (ev.FAULT_EVENTS, ev.FDI_REPORTS, ev.ACTUATOR_LIMITS, ev.GRAPH_ADJACENCY)})
    faults = ev.fault_events(meta)
    assert [(f.agent, f.actuators, f.kind, f.onset) for f in faults] == [
        (1, (0, 2), "loe", 10.0), (2, (1,), "lock", 12.0), (1, (1,), "float", 15.0), (2, (0,), "loe", 18.0)
    ]  # fmt: skip
    assert faults[0].effectiveness == "0.6 + 0.3*cos(t/3)" and faults[0].min_effectiveness == 0.5
    reports = ev.fdi_reports(meta)
    assert reports is not None and [(r.agent, r.detected_at, r.severity) for r in reports] == [
        (1, 11.5, (0.4, 0.0, 0.3)), (2, 19.0, (0.4, 0.4, 0.4))
    ]  # fmt: skip
    limits = ev.actuator_limits(meta)
    assert limits is not None and limits[0].shape == (2, 3) and limits[1][0].tolist() == [20.0, 20.0, 5.0]
    np.testing.assert_array_equal(ev.graph_adjacency(meta), run.adjacency)
    assert meta[ev.FDI_ESTIMATOR] is False


def test_the_recorded_effectiveness_is_the_plants(mixed: LoadedScenario) -> None:
    run = all_runs(mixed)[0]
    context = CaseContext.from_runs([run])
    t = np.linspace(0.0, 22.0, 89)
    k = context.true_effectiveness(t)
    plant = np.stack([run.problem.actuator.effectiveness(float(x)) for x in t])  # type: ignore[union-attr]
    plant[t >= 15.0, 0, 1] = 0.0  # the float fault: k = 0 from its onset (the figure's convention)
    np.testing.assert_array_equal(k, plant)
    assert k[-1, 0, 0] == max(0.5, 0.6 + 0.3 * np.cos(22.0 / 3))  # the clip of the time-varying LOE


def _assert_same(a: CaseContext, b: CaseContext) -> None:
    assert (a.faults, a.reports, a.n_agents) == (b.faults, b.reports, b.n_agents)
    assert (a.limits is None) == (b.limits is None) and (a.adjacency is None) == (b.adjacency is None)
    for x, y in ((a.limits, b.limits), ((a.adjacency,), (b.adjacency,))):
        for u, v in zip(x or (), y or (), strict=True):
            np.testing.assert_array_equal(u, v)


def test_the_results_carry_the_records_and_the_figures_read_them(mixed: LoadedScenario) -> None:
    runs = all_runs(mixed)
    outcomes = [run_built(r) for r in runs]
    for case in ("ftc", "no ftc"):
        of_case = [r for r in runs if r.case == case]
        from_results = CaseContext.from_outcomes([o for o in outcomes if o.case == case])
        _assert_same(from_results, CaseContext.from_runs(of_case))
    ftc = CaseContext.from_outcomes([o for o in outcomes if o.case == "ftc"])
    assert ftc.fault_onsets() == {1: 10.0, 2: 12.0} and ftc.detections() == {1: 11.5, 2: 19.0}
    assert CaseContext.from_outcomes([o for o in outcomes if o.case == "no ftc"]).detections() == {}  # nothing told
    spec = mixed.cases[0].spec
    from_spec = CaseContext.from_spec(spec, "mixed.toml")
    assert from_spec.detections() == ftc.detections() and from_spec.faults == ftc.faults
    assert ftc.limits is not None and from_spec.limits is not None
    np.testing.assert_array_equal(ftc.limits[1], from_spec.limits[1])


def test_fdi_csv_is_made_from_the_results_alone(mixed: LoadedScenario) -> None:
    from shoal.study import fdi_table as study_fdi

    runs = all_runs(mixed)[:1]
    outcome = run_built(runs[0])
    assert wants_fdi_table([outcome.result.metadata]) and study_fdi.wants_fdi_table(runs)
    rows = fdi_rows([outcome])
    assert rows == study_fdi.fdi_rows(runs, [outcome])
    assert all(set(r) == set(FDI_COLUMNS) for r in rows)
    got = {(r["agent"], r["actuator"]): (r["fault_onset"], r["true_severity"], r["isolated_at"]) for r in rows}
    assert got == {
        (1, "surge"): (10.0, "", 11.5),  # a time-varying LOE has no one severity
        (1, "sway"): (15.0, 1.0, ""),  # a float fault; the report says nothing of sway
        (1, "yaw"): (10.0, "", 11.5),
        (2, "surge"): (18.0, 0.4, 19.0),
        (2, "sway"): (12.0, "", 19.0),  # lock-in-place: no severity
        (2, "yaw"): ("", "", 19.0),  # reported, never faulty: a false alarm
    }
    assert not wants_fdi_table([{ev.FAULT_EVENTS: (), ev.FDI_ESTIMATOR: False}])
    assert wants_fdi_table([{ev.FAULT_EVENTS: (), ev.FDI_ESTIMATOR: True}])


_SRC = Path(__file__).resolve().parents[1] / "src" / "shoal"
_DOMAIN = ("control", "vehicles", "faults", "sensing", "diagnosis", "environment", "network")


def _imports(package: str) -> list[tuple[str, str]]:
    """(file, imported module) of every import statement under ``src/shoal/<package>``, lazy ones included."""
    out = []
    for path in sorted((_SRC / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                out.append((path.name, node.module))
            elif isinstance(node, ast.Import):
                out.extend((path.name, alias.name) for alias in node.names)
    return out


@pytest.mark.parametrize("package", ["io", "plots", "report"])
def test_the_outputs_import_no_study_and_no_block(package: str) -> None:
    forbidden = ("shoal.study", *(f"shoal.{d}" for d in _DOMAIN))
    bad = [(f, m) for f, m in _imports(package) if m.startswith(forbidden)]
    assert not bad, f"shoal.{package} imports {bad}: outputs read results (shoal.io.events), not studies or blocks"


def test_building_a_scenario_imports_no_engine() -> None:
    bad = [(f, m) for f, m in _imports("scenarios") if m.startswith("shoal.sim.engines") or m == "shoal.sim.simulate"]
    assert not bad, f"shoal.scenarios imports {bad}: the engines judge what they can run, when a run starts"

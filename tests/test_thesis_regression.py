"""Regression against the thesis' published numbers (stated tolerances).

The calibrated reading (docs/thesis-notes.md, section 1) was fitted on the
steady-state errors of scenario 3.1 (Tables 3.16-3.21) and is kept fixed
for every other experiment.  These tests pin what it reproduces and what,
for documented reasons, it does not.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shoal.reproduce.compare import ComparisonRow, compare_scenario, load_thesis_tables
from shoal.scenarios.loader import load_scenario
from shoal.study.runner import RunOutcome, all_runs, run_built

SS_TOL = 0.05  # the project's target for the fault-free steady-state errors


@pytest.fixture(scope="module")
def scenario_3_1() -> list[RunOutcome]:
    return [run_built(r) for r in all_runs(load_scenario("thesis/3.7.4.1"))]


@pytest.fixture(scope="module")
def rows_3_1(scenario_3_1: list[RunOutcome]) -> list[ComparisonRow]:
    values = [v for v in load_thesis_tables() if v.scenario == "thesis/3.7.4.1"]
    return compare_scenario(values, scenario_3_1)


def _sel(
    rows: list[ComparisonRow], *, scheme: str, metric: str, dofs: tuple[str, ...], team: bool = False
) -> list[ComparisonRow]:
    out = []
    for r in rows:
        if r.column != f"{scheme} {metric}":
            continue
        is_team = "agent team" in r.row
        if is_team != team:
            continue
        if r.row.split()[-1] in dofs:
            out.append(r)
    return out


def test_table_3_16_team_steady_state_semi_within_5_percent(rows_3_1: list[ComparisonRow]) -> None:
    team = _sel(rows_3_1, scheme="semi_desired", metric="steady_state_error", dofs=("all",), team=True)
    assert len(team) == 5
    for r in team:
        assert abs(r.rel_diff) <= SS_TOL, r


def test_tables_3_17_to_3_21_semi_steady_state_x_y(rows_3_1: list[ComparisonRow]) -> None:
    """47 of the 50 x/y entries within 5 %; the 3 others are thesis outliers (see thesis-notes)."""
    sel = _sel(rows_3_1, scheme="semi_desired", metric="steady_state_error", dofs=("x", "y"))
    assert len(sel) == 50
    misses = [r for r in sel if abs(r.rel_diff) > SS_TOL]
    assert len(misses) <= 3, misses
    # the misses are exactly the entries that differ from their own neighbours in the thesis
    for r in misses:
        assert r.row in ("case 4 agent 2 y", "case 4 agent 3 y", "case 5 agent 6 x"), r


def test_steady_state_is_uniform_across_agents_and_models(scenario_3_1: list[RunOutcome]) -> None:
    """Under uniform pinning every agent (both vehicle models) has the same steady state, as the tables show."""
    for o in scenario_3_1:
        ss = o.metrics["steady_state_error"]
        assert np.ptp(ss[:, 0]) < 1e-3 * ss[:, 0].mean()
        assert np.ptp(ss[:, 1]) < 1e-2 * ss[:, 1].mean()


def test_semi_and_centralized_share_the_steady_state(scenario_3_1: list[RunOutcome]) -> None:
    """The documented reason the centralized column (uniformly ~10 % lower in the thesis) is not reproduced."""
    by = {(o.case, o.scheme): o for o in scenario_3_1}
    for case in ("1", "2", "3", "4", "5"):
        semi = by[(case, "semi_desired")].metrics["steady_state_error"]
        cent = by[(case, "centralized")].metrics["steady_state_error"]
        assert np.allclose(semi[:, :2], cent[:, :2], rtol=1e-2)


def test_literal_reading_does_not_reproduce_the_tables() -> None:
    """With the text's pinning (only agent 1 hears the leader) the lag grows along the ring (thesis-notes 1)."""
    loaded = load_scenario("thesis/3.7.4.1-literal")
    case4 = next(r for r in all_runs(loaded) if r.case == "4" and r.scheme == "semi_desired")
    ss = run_built(case4).metrics["steady_state_error"][:, 0]
    assert ss.max() > 1.5 * ss.min()  # not uniform: the lag grows with the distance from agent 1
    assert int(np.argmin(ss)) == 0  # the pinned agent lags least
    assert ss.min() > 3 * 0.2635  # every agent far from the published, uniform 0.2635 m


def test_team_rms_definition_reproduces_table_3_16_from_table_3_17() -> None:
    """Team values are the RMS over agents and dofs of the per-agent tables (checked on the thesis' own numbers)."""
    vals = load_thesis_tables()
    per_agent = [v.value for v in vals if v.table == "3.17" and v.scheme == "semi_desired" and v.metric == "max_error"]
    team = [
        v.value for v in vals if v.table == "3.16" and v.case == "1" and v.scheme == "semi_desired" and v.metric == "max_error"
    ]
    assert len(per_agent) == 9 and len(team) == 1
    assert math.isclose(math.sqrt(sum(x * x for x in per_agent) / 9), team[0], rel_tol=1e-4)


@pytest.mark.parametrize("scenario", ["thesis/3.7.2", "thesis/3.7.3"])
def test_qualitative_orderings_chapter_3(scenario: str) -> None:
    """3.7.2: the centralized scheme settles fastest with the largest effort; 3.7.3: DSC beats MD on settling."""
    outs = {o.scheme: o for o in (run_built(r) for r in all_runs(load_scenario(scenario)))}
    assert all(o.ok for o in outs.values())

    def team(o: RunOutcome, m: str) -> float:
        v = o.metrics[m]
        return float(np.sqrt(np.nanmean(v * v)))

    if scenario == "thesis/3.7.2":
        assert team(outs["centralized"], "max_abs_control_effort") > team(outs["semi_desired"], "max_abs_control_effort")
        assert team(outs["centralized"], "max_abs_control_effort") > team(outs["decentralized"], "max_abs_control_effort")
    else:
        dsc = team(outs["semi_desired"], "settling_time")
        for md in ("md_semi", "md_decentralized", "md_centralized"):
            assert dsc < team(outs[md], "settling_time"), md


def _delay_run(severity: float, delay: float, dt: float) -> tuple[str, bool]:
    import copy

    from shoal.scenarios.build import build_runs
    from shoal.scenarios.loader import load_raw
    from shoal.sim.simulate import simulate
    from shoal.study.tolerance import RecoveryCriterion

    raw = copy.deepcopy({k: v for k, v in load_scenario("thesis/4.3.3.2").raw.items() if k != "cases"})
    for f in raw["faults"]:
        f["severity"] = severity
    raw["fdi"] = {"mode": "perfect", "delay": delay}
    raw["simulation"]["dt"] = dt
    run = build_runs(load_raw(raw, "t").cases[0].spec, "t")[0]
    res = simulate(run.problem, integrator=run.integrator, record_every=5, divergence_threshold=1e4)
    ok = RecoveryCriterion().recovered(res, 20.0 + delay)
    return res.status, ok


def test_table_4_18_delay_limits_are_an_integration_artefact() -> None:
    """Table 4.18: 95 % LOE recovers only if detected within 1 s.  The control law recovers from any
    delay; the limit appears only with a coarse explicit step (dt = 0.05 s), where the high-gain
    compensation (1 + delta1/varsigma = 81 at 95 %) makes the integration unstable."""
    for delay in (1.0, 5.0, 9.0):
        assert _delay_run(0.95, delay, 0.005) == ("ok", True)
        assert _delay_run(0.95, delay, 0.01) == ("ok", True)
    for dt in (0.025, 0.05):
        assert _delay_run(0.95, 5.0, dt)[0] == "diverged"
    assert _delay_run(0.95, 1.0, 0.05) == ("ok", True)  # short delays survive even the coarse step

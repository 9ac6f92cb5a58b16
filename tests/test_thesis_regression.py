"""Regression against the thesis' published numbers (stated tolerances).

The default reading (docs/thesis-notes.md, section 1: uncertainty as a
body-frame force, consensus smoothing 0.49 with 0.41 for the centralized
scheme, steady-state error = max over the last 25 s of a 100 s run) is the
candidate with the best cross-validated match over chapters 3 and 4
(``tools/compare_readings.py``).  These tests pin what it reproduces, what it
does not, and that the previous reading (the ``reading-2026-12`` overlay) is
still one ``include`` away.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shoal.reproduce.compare import ComparisonRow, compare_scenario, load_thesis_tables
from shoal.scenarios.loader import load_scenario
from shoal.study.runner import RunOutcome, all_runs, run_built

SS_TOL = 0.05  # the project's target for the fault-free steady-state errors
OLD = "overlays/reading-2026-12"


def _outcomes(name: str, overlays: tuple[str, ...] = ()) -> list[RunOutcome]:
    return [run_built(r) for r in all_runs(load_scenario(name, overlays=overlays))]


def _rows(name: str, outcomes: list[RunOutcome]) -> list[ComparisonRow]:
    values = load_thesis_tables()
    return compare_scenario([v for v in values if v.scenario == name], outcomes, reference=values)


@pytest.fixture(scope="module")
def scenario_3_1() -> list[RunOutcome]:
    return _outcomes("thesis/3.7.4.1")


@pytest.fixture(scope="module")
def rows_3_1(scenario_3_1: list[RunOutcome]) -> list[ComparisonRow]:
    return _rows("thesis/3.7.4.1", scenario_3_1)


@pytest.fixture(scope="module")
def rows_3_1_old() -> list[ComparisonRow]:
    return _rows("thesis/3.7.4.1", _outcomes("thesis/3.7.4.1", (OLD,)))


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


def test_tables_3_17_to_3_21_steady_state_x_both_schemes(rows_3_1: list[ComparisonRow]) -> None:
    """x: 24 of 25 semi-decentralized and 19 of 25 centralized entries within 5 % (the per-scheme smoothing)."""
    semi = _sel(rows_3_1, scheme="semi_desired", metric="steady_state_error", dofs=("x",))
    cen = _sel(rows_3_1, scheme="centralized", metric="steady_state_error", dofs=("x",))
    assert len(semi) == len(cen) == 25
    semi_miss = [r for r in semi if abs(r.rel_diff) > SS_TOL]
    assert [r.row for r in semi_miss] == ["case 5 agent 6 x"], semi_miss  # the thesis' outlier 0.233 (thesis-notes 3)
    cen_miss = [r for r in cen if abs(r.rel_diff) > SS_TOL]
    assert len(cen_miss) <= 6, cen_miss
    # the misses include case 4, whose centralized 0.1259 Table 3.25 contradicts (0.2347 for the same run)
    assert {r.row.split()[1] for r in cen_miss} >= {"4"}


def test_tables_3_17_to_3_21_steady_state_y_depends_on_the_reading(
    rows_3_1: list[ComparisonRow], rows_3_1_old: list[ComparisonRow]
) -> None:
    """y: the default reading is 45-65 % high (its steady lag, 0.047-0.049 m against 0.030-0.032) except at the two
    thesis outliers (case 4 agents 2, 3: 0.039, 0.037); the 2026-12 reading is within 5 % for 23 of 25 entries."""
    new = _sel(rows_3_1, scheme="semi_desired", metric="steady_state_error", dofs=("y",))
    outliers = ("case 4 agent 2 y", "case 4 agent 3 y")
    assert all(0.45 <= r.rel_diff <= 0.65 for r in new if r.row not in outliers), [r.rel_diff for r in new]
    old = _sel(rows_3_1_old, scheme="semi_desired", metric="steady_state_error", dofs=("y",))
    assert sum(abs(r.rel_diff) <= SS_TOL for r in old) >= 23


def test_reading_2026_12_overlay_still_reproduces_its_fit(rows_3_1_old: list[ComparisonRow]) -> None:
    """The overlay restores the previous reading: 47 of 50 semi x/y entries within 5 %, Table 3.16 5/5."""
    sel = _sel(rows_3_1_old, scheme="semi_desired", metric="steady_state_error", dofs=("x", "y"))
    misses = [r for r in sel if abs(r.rel_diff) > SS_TOL]
    assert len(sel) == 50 and len(misses) <= 3, misses
    for r in misses:
        assert r.row in ("case 4 agent 2 y", "case 4 agent 3 y", "case 5 agent 6 x"), r
    team = _sel(rows_3_1_old, scheme="semi_desired", metric="steady_state_error", dofs=("all",), team=True)
    assert all(abs(r.rel_diff) <= SS_TOL for r in team)


def test_steady_state_is_uniform_across_agents_and_models(scenario_3_1: list[RunOutcome]) -> None:
    """Under uniform pinning every agent (both vehicle models) has the same steady-state x error, as the tables show."""
    for o in scenario_3_1:
        ss = o.metrics["steady_state_error"]
        assert np.ptp(ss[:, 0]) < 1e-2 * ss[:, 0].mean()


def test_k3_argument_centralized_equals_semi_when_only_the_graph_differs(tmp_path: object) -> None:
    """Scenario 3.1 case 1: G1 (a ring of three) is the complete graph K3, so with one smoothing constant the
    centralized and semi-decentralized schemes give identical numbers -- while Table 3.17 prints cen/semi = 0.89.
    Only a per-scheme constant separates them; the default reading's 0.41 / 0.49 gives 0.89 +- 3 %."""
    from pathlib import Path

    overlay = Path(str(tmp_path)) / "same.toml"
    overlay.write_text("[schemes.centralized.controller]\nconsensus_smoothing = 0.49\n")
    runs = [r for r in all_runs(load_scenario("thesis/3.7.4.1", overlays=[str(overlay)])) if r.case == "1"]
    outs = {o.scheme: o for o in (run_built(r) for r in runs)}
    for m in ("steady_state_error", "max_error", "settling_time"):
        assert np.array_equal(outs["semi_desired"].metrics[m], outs["centralized"].metrics[m]), m
    default = {o.scheme: o for o in (run_built(r) for r in all_runs(load_scenario("thesis/3.7.4.1")) if r.case == "1")}
    ratio = (
        default["centralized"].metrics["steady_state_error"][:, 0] / default["semi_desired"].metrics["steady_state_error"][:, 0]
    )
    thesis = {(v.scheme, v.agent): v.value for v in load_thesis_tables() if v.table == "3.17" and v.dof == "x"}
    thesis_ratio = thesis[("centralized", "1")] / thesis[("semi_desired", "1")]
    assert math.isclose(thesis_ratio, 0.89, abs_tol=0.01)
    assert np.all(np.abs(ratio / thesis_ratio - 1) < 0.03), ratio


def test_chapter_4_fault_free_lag_and_table_3_4_magnitude() -> None:
    """Two numbers only the default reading reaches.  Table 4.12: the fault-free agents' max error after t_f is a
    pure consensus lag, x 0.262-0.263 (semi) / 0.235 (centralized): within 5 % at smoothing 0.49 / 0.41 (the 2026-12
    reading's 1.0 gives about +45 %).  Table 3.4: team steady-state errors of 1e-3 to 9e-3 m, which the body-frame
    force gives (1.6e-3) and the earth-frame acceleration does not (0.06)."""
    rows = _rows("thesis/4.3.3.1", _outcomes("thesis/4.3.3.1"))
    lag = [r for r in rows if r.table == "4.12" and r.row in ("case 1 agent 2 x", "case 1 agent 4 x", "case 1 agent 5 x")]
    lag = [r for r in lag if r.column.endswith("max_error_after_fault")]
    assert len(lag) == 6
    assert all(abs(r.rel_diff) <= SS_TOL for r in lag), [(r.row, r.column, r.rel_diff) for r in lag]
    t34 = [r for r in _rows("thesis/3.7.2", _outcomes("thesis/3.7.2")) if r.table == "3.4" and "steady_state" in r.column]
    assert len(t34) == 3 and all(1e-3 <= r.shoal <= 1e-2 for r in t34), [r.shoal for r in t34]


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


def _delay_run(severity: float, delay: float, dt: float, overlays: tuple[str, ...] = ()) -> tuple[str, bool]:
    import copy

    from shoal.scenarios.build import build_runs
    from shoal.scenarios.loader import load_raw
    from shoal.sim.simulate import simulate
    from shoal.study.tolerance import RecoveryCriterion

    raw = copy.deepcopy({k: v for k, v in load_scenario("thesis/4.3.3.2", overlays=overlays).raw.items() if k != "cases"})
    for f in raw["faults"]:
        f["severity"] = severity
    raw["fdi"] = {"mode": "perfect", "delay": delay}
    raw["simulation"]["dt"] = dt
    run = build_runs(load_raw(raw, "t").cases[0].spec, "t")[0]
    res = simulate(run.problem, integrator=run.integrator, record_every=5, divergence_threshold=1e4)
    ok = RecoveryCriterion().recovered(res, 20.0 + delay)
    return res.status, ok


def test_table_4_18_delay_limits_are_not_a_property_of_the_control_law() -> None:
    """Table 4.18: 95 % LOE recovers only if detected within 1 s.  In the default reading the control law recovers
    from 1, 5 and 9 s delays at every step from 0.005 to 0.05 s.  Only with the uncertainty as an earth-frame
    acceleration (the reading-2026-12 overlay) does a coarse explicit step (dt >= 0.025 s) diverge after a 5 s
    delay, where the high-gain compensation (1 + delta1/varsigma = 81 at 95 %) makes the integration unstable."""
    for delay in (1.0, 5.0, 9.0):
        for dt in (0.005, 0.01, 0.05):
            assert _delay_run(0.95, delay, dt) == ("ok", True), (delay, dt)
    for dt in (0.025, 0.05):
        assert _delay_run(0.95, 5.0, dt, (OLD,))[0] == "diverged"
    assert _delay_run(0.95, 1.0, 0.05, (OLD,)) == ("ok", True)  # short delays survive even the coarse step

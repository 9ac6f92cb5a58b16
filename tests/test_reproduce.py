"""`shoal reproduce`: the comparison table, the per-section report with claims, the figures."""

from __future__ import annotations

import csv
from pathlib import Path

from typer.testing import CliRunner

from shoal.cli.main import app
from shoal.reproduce.claims import CLAIMS, check_claims
from shoal.reproduce.compare import load_thesis_tables
from shoal.scenarios.loader import bundled_names, load_scenario
from shoal.study.runner import all_runs, run_built


def test_reproduce_one_section(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["reproduce", "3.7.2", "-o", str(tmp_path), "-q"])
    assert res.exit_code == 0, res.output
    with (tmp_path / "comparison.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["table", "row", "column", "thesis", "shoal", "rel_diff", "status", "note"]
    published = [v for v in load_thesis_tables() if v.scenario == "thesis/3.7.2"]
    assert len(rows) == len(published)
    assert {r["status"] for r in rows} <= {"match", "differs", "not_comparable"}
    assert any(r["status"] == "match" for r in rows)
    md = (tmp_path / "REPRODUCTION.md").read_text()
    assert "## 3.7.2 Centralized vs decentralized vs semi-decentralized DSC" in md
    assert "| claim | verdict | evidence |" in md
    figs = sorted(p.name for p in (tmp_path / "figures").glob("figure-3.*.png"))
    assert "figure-3.12.png" in figs and "figure-3.20.png" in figs


def test_every_claim_set_names_a_bundled_scenario_and_evaluates() -> None:
    assert set(CLAIMS) <= set(bundled_names())
    outs = [run_built(r) for r in all_runs(load_scenario("thesis/3.7.1"))]
    claims = check_claims("thesis/3.7.1", outs)
    assert len(claims) == 2 and all(c.holds is not None and c.evidence for c in claims)
    assert check_claims("thesis/3.7.4.1-literal", outs) == []


def test_chapter_4_team_rows_are_the_rms_over_the_printed_cells() -> None:
    """Table 4.11 (recovery) = RMS over the printed (faulty agents') cells of Tables 4.12-4.17, not over all agents;
    Table 4.10 (max error after t_f) = RMS over every agent's cells.  Checked on the thesis' own numbers."""
    import math

    from shoal.reproduce.compare import team_cells

    vals = load_thesis_tables()
    cells = team_cells(vals)
    per = {(v.case, v.scheme, v.metric, v.agent, v.dof): v.value for v in vals if v.table in {f"4.{k}" for k in range(12, 18)}}
    for team in (v for v in vals if v.table in ("4.10", "4.11")):
        listed = cells[(team.scenario, team.case, team.scheme, team.metric)]
        xs = [per[(team.case, team.scheme, team.metric, str(a + 1), "xyz"[d] if d < 2 else "psi")] for a, d in listed]
        assert math.isclose(math.sqrt(sum(x * x for x in xs) / len(xs)), team.value, rel_tol=2e-5), team
        if team.metric == "recovery_time":
            n_agents = 6 if team.case in ("1", "2", "3") else 4
            assert len(listed) < 3 * n_agents  # the healthy agents' "~0" cells are not printed
            over_all = math.sqrt(sum(x * x for x in xs) / (3 * n_agents))
            assert not math.isclose(over_all, team.value, rel_tol=0.05)


def test_team_row_counts_the_printed_cells_and_leaves_out_shoals_near_zero_recoveries() -> None:
    import numpy as np

    from shoal.reproduce.compare import ThesisValue, compare_scenario
    from shoal.study.runner import RunOutcome

    scn = "thesis/4.3.3.1"
    vals = [
        ThesisValue("4.11", scn, "1", "semi_desired", "team", "all", "recovery_time", 2.0, ""),
        ThesisValue("4.12", scn, "1", "semi_desired", "1", "x", "recovery_time", 2.0, ""),
        ThesisValue("4.12", scn, "1", "semi_desired", "1", "y", "recovery_time", 2.0, ""),
        ThesisValue("4.12", scn, "1", "semi_desired", "2", "x", "recovery_time", 2.0, ""),
    ]
    rec = np.zeros((3, 3))
    rec[0, 0], rec[0, 1], rec[1, 0] = 2.0, 2.0, 0.01  # agent 2's x recovers at once: a "~0" cell
    rec[2, :] = 9.0  # agent 3 is not in the per-agent table: not counted
    out = RunOutcome("1", "semi_desired", "s", object(), {"recovery_time": rec})  # type: ignore[arg-type]
    team = compare_scenario(vals, [out])[0]
    assert team.shoal == 2.0 and team.status == "match"
    # only the team row given: the cells come from the reference values
    alone = compare_scenario(vals[:1], [out], reference=vals)[0]
    assert alone.shoal == 2.0


def test_claim_needs_a_margin_and_prints_it() -> None:
    from shoal.reproduce.claims import CLAIM_MARGIN, _chain, lower, margin

    assert CLAIM_MARGIN == 0.01
    assert lower(0.98, 1.0) and not lower(0.995, 1.0) and not lower(1.0, 1.0)
    assert not lower(float("nan"), 1.0)
    assert abs(margin(0.9, 1.0) - 0.1) < 1e-12
    ok, ev = _chain({"a": 1.0, "b": 1.005, "c": 2.0}, ["a", "b", "c"])
    assert not ok  # a < b only within rounding
    assert "a < b: +0.5%" in ev and "b < c: +49.8%" in ev


def test_reproduction_opens_with_a_verdict() -> None:
    from shoal.reproduce.claims import ClaimResult
    from shoal.reproduce.compare import ComparisonRow
    from shoal.reproduce.report import reproduction_markdown

    rows = [ComparisonRow("3.17", "r", "semi_desired steady_state_error", 1.0, 1.01, 0.01, "match", "")]
    summary = [{"table": "3.17", "metric": "steady_state_error", "numbers": 1, "match": 1, "differs": 0, "not_comparable": 0}]
    summary[0]["median_abs_rel_diff"] = 0.01
    md = reproduction_markdown(rows, summary, [ClaimResult("3.7.2", "c", True, "e")], {"3.17": "3.7.4.1"})
    head = md.split("## 3.7")[0]
    assert "## Verdict" in head and "steady_state_error: Tables 3.17" in head
    assert "K3" in head and "Depends on the reading" in head
    assert len(head.splitlines()) < 60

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

"""`shoal calibrate`: parameter syntax, overlays, CV splits, the fit recovering known constants, the cache, the CLI."""

from __future__ import annotations

import csv
import math
import textwrap
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner

from shoal.cli.main import app
from shoal.errors import ScenarioError
from shoal.reproduce.compare import TABLE_COLUMNS, ThesisValue, compare_scenario
from shoal.scenarios.loader import apply_overlay, bundled_names, load_raw, load_scenario, read_overlay
from shoal.sim.result import DOF_EARTH
from shoal.study.calibrate import (
    CalibrationError,
    calibrate,
    cv_folds,
    load_sources,
    overlay_from_values,
    overlay_toml,
    parse_parameter,
    select_targets,
)
from shoal.study.runner import run_scenario

Writer = Callable[..., Path]

SCENARIO = """
[scenario]
name = "calib-test"

[simulation]
t_final = 6.0
dt = 0.02
record_every = 1

[fleet]
vehicles = ["thesis-model-1", "thesis-model-2", "thesis-model-2"]
initial_eta = [[0.3, 1.0, 1.0], [0.4, 1.2, 0.5], [0.3, 0.1, 1.0]]
initial_nu = [[0.1, 0.04, 0.4], [0.02, 0.12, 0.03], [0.05, 0.02, 0.15]]

[graph]
thesis = "G1"
pinned = "all"

[formation]
shape = "polygon"
radius = 6.0

[reference]
x = "9*cos(t/9)"
y = "t/3"
psi = "pi/6"

[controller]
consensus_smoothing = 1.0

[metrics]
steady_window = 1.0

[[schemes]]
id = "semi_desired"

[[schemes]]
id = "centralized"
"""


def _synthetic_targets(path: Path, truth: dict[str, object]) -> list[ThesisValue]:
    """Published numbers made from a shoal run of the scenario at ``truth`` (the overlay of those values)."""
    loaded = load_raw(apply_overlay(load_scenario(path).raw, overlay_from_values(truth)), str(path))
    out = []
    for o in run_scenario(loaded):
        for metric in ("steady_state_error", "max_error"):
            for a in range(3):
                for d, dof in enumerate(DOF_EARTH[:2]):
                    v = float(o.metrics[metric][a, d])
                    out.append(ThesisValue(f"9.{1 + d}", str(path), "", o.scheme, str(a + 1), dof, metric, v, ""))
    return out


@pytest.fixture
def scenario_path(write_scenario: Writer) -> Path:
    return write_scenario(SCENARIO, "calib.toml")


# --- parameters -------------------------------------------------------------------------------------------------
def test_parse_parameter_forms() -> None:
    p = parse_parameter("controller.consensus_smoothing=0.2:2:log")
    assert (p.low, p.high, p.log, p.discrete, p.scheme) == (0.2, 2.0, True, False, None)
    assert math.isclose(p.from_unit(p.to_unit(0.7)), 0.7)
    q = parse_parameter("uncertainty.frame=body_force,earth_acceleration")
    assert q.choices == ("body_force", "earth_acceleration")
    r = parse_parameter("schemes.centralized.controller.consensus_smoothing=0.1:1")
    assert r.scheme == "centralized" and not r.log


@pytest.mark.parametrize(
    "text",
    ["controller.lambda1", "controller.lambda1=2:1", "controller.lambda1=0:1:log", "faults[0].severity=0.1:0.5", "x=1,2"],
)
def test_parse_parameter_rejects(text: str) -> None:
    with pytest.raises(Exception, match="--param"):
        parse_parameter(text)


# --- overlays -----------------------------------------------------------------------------------------------------
def test_overlay_include_relative_path_and_per_scheme(write_scenario: Writer, scenario_path: Path) -> None:
    overlay = {"controller.consensus_smoothing": 0.5, "schemes.centralized.controller.lambda1": 3.0, "schemes.md_semi.md.a": 1.0}
    write_scenario(overlay_toml(overlay, "test"), "reading.toml")
    path = write_scenario('include = ["reading.toml"]\n' + textwrap.dedent(SCENARIO), "with-include.toml")
    loaded = load_scenario(path)
    assert "include" not in loaded.raw
    spec = loaded.cases[0].spec
    assert spec.controller.consensus_smoothing == 0.5
    by = {s.id: s for s in spec.schemes}
    assert by["centralized"].controller == {"lambda1": 3.0}  # per-scheme override, only for that scheme
    assert by["semi_desired"].controller == {}
    # an --overlay given at load time goes after the file's includes
    other = write_scenario(overlay_toml({"controller.consensus_smoothing": 0.8}), "other.toml")
    assert load_scenario(path, overlays=[str(other)]).spec.controller.consensus_smoothing == 0.8


def test_bundled_overlay_and_errors(write_scenario: Writer) -> None:
    data, origin = read_overlay("overlays/reading-2026-12")
    assert origin == "overlays/reading-2026-12" and "controller" in data
    assert not any(n.startswith("overlays/") for n in bundled_names())
    # the previous reading restored on the new default, including its per-scenario run lengths
    old = [load_scenario(n, overlays=["overlays/reading-2026-12"]).spec for n in ("thesis/3.7.4.1", "thesis/3.7.3")]
    assert [s.simulation.t_final for s in old] == [60.0, 100.0]
    assert old[0].uncertainty.frame == "earth_acceleration" and old[0].metrics.steady_statistic == "rms"
    assert {s.id: s.controller.get("consensus_smoothing") for s in old[0].schemes} == {"semi_desired": None, "centralized": 1.0}
    assert old[0].controller.consensus_smoothing == 1.0
    new = load_scenario("thesis/3.7.4.1").spec
    assert new.uncertainty.frame == "body_force" and new.simulation.t_final == 100.0
    with pytest.raises(ScenarioError, match="unknown overlay"):
        read_overlay("overlays/no-such-reading")
    bad = write_scenario("[cases]\nx = 1\n", "bad.toml")
    with pytest.raises(ScenarioError, match="may set only"):
        read_overlay(str(bad))
    with pytest.raises(ScenarioError, match="no such overlay"):
        load_raw({"include": ["missing.toml"], **load_scenario("thesis/3.7.1").raw}, "thesis/3.7.1")


def test_per_scheme_override_changes_only_that_scheme(scenario_path: Path) -> None:
    raw = load_scenario(scenario_path).raw
    loaded = load_raw(apply_overlay(raw, overlay_from_values({"schemes.centralized.controller.consensus_smoothing": 0.3})))
    outs = {o.scheme: o for o in run_scenario(loaded)}
    base = {o.scheme: o for o in run_scenario(load_scenario(scenario_path))}
    assert (outs["semi_desired"].metrics["max_error"] == base["semi_desired"].metrics["max_error"]).all()
    assert not (outs["centralized"].metrics["max_error"] == base["centralized"].metrics["max_error"]).all()


# --- cross-validation and target selection ---------------------------------------------------------------------------
def _tv(table: str, scenario: str) -> ThesisValue:
    return ThesisValue(table, scenario, "", "semi_desired", "1", "x", "max_error", 1.0, "")


def test_cv_folds_leave_one_scenario_out_and_k_fold_over_tables() -> None:
    ts = [_tv("3.16", "a"), _tv("3.17", "a"), _tv("3.23", "b"), _tv("3.25", "b"), _tv("3.25", "b")]
    folds = cv_folds(ts, "scenario")
    assert folds == [([2, 3, 4], [0, 1]), ([0, 1], [2, 3, 4])]
    k2 = cv_folds(ts, "tables", 2)
    assert k2 == [([1, 3, 4], [0, 2]), ([0, 2], [1, 3, 4])]  # tables sorted 3.16, 3.17, 3.23, 3.25 -> folds 0,1,0,1
    for train, test in k2:
        assert set(train).isdisjoint(test) and sorted(train + test) == list(range(len(ts)))
    assert cv_folds(ts, "none") == []
    with pytest.raises(CalibrationError):
        cv_folds([_tv("3.16", "a")], "scenario")
    with pytest.raises(CalibrationError):
        cv_folds(ts, "tables", 5)


def test_select_targets_ranges_and_chapters() -> None:
    ts = [_tv("3.4", "a"), _tv("3.16", "a"), _tv("3.20", "a"), _tv("3.25", "a"), _tv("4.10", "b")]
    assert [t.table for t in select_targets(ts, "3.16-3.21")] == ["3.16", "3.20"]
    assert [t.table for t in select_targets(ts, "4,3.4")] == ["3.4", "4.10"]
    with pytest.raises(CalibrationError, match="select no"):
        select_targets(ts, "5")
    with pytest.raises(CalibrationError, match="no published numbers of"):
        select_targets(ts, "", "nonsense")


# --- the fit --------------------------------------------------------------------------------------------------------
def test_calibrate_recovers_known_constants_and_resumes(scenario_path: Path, tmp_path: Path) -> None:
    """Numbers made by shoal at smoothing 0.6 (centralized: 0.35) and the body-force frame: the fit finds them."""
    truth = {
        "uncertainty.frame": "body_force",
        "controller.consensus_smoothing": 0.6,
        "schemes.centralized.controller.consensus_smoothing": 0.35,
    }
    targets = _synthetic_targets(scenario_path, truth)
    sources = load_sources([str(scenario_path)])
    params = [
        parse_parameter("uncertainty.frame=earth_acceleration,body_force"),
        parse_parameter("controller.consensus_smoothing=0.2:2:log"),
        parse_parameter("schemes.centralized.controller.consensus_smoothing=0.1:2:log"),
    ]
    cache = tmp_path / "cache"
    c = calibrate(sources, targets, params, compare_scenario, cv="tables", folds=2, cache_dir=cache)
    v = c.fit.values
    assert v["uncertainty.frame"] == "body_force"
    assert math.isclose(v["controller.consensus_smoothing"], 0.6, rel_tol=0.01)
    assert math.isclose(v["schemes.centralized.controller.consensus_smoothing"], 0.35, rel_tol=0.01)
    assert c.in_sample[0] == 1.0  # every synthetic number matches at the fit
    assert len(c.folds) == 2 and all(not math.isnan(s.out_match) for s in c.tables)
    # resumable: the same calibration again is answered from the cache
    again = calibrate(sources, targets, params, compare_scenario, cv="tables", folds=2, cache_dir=cache)
    assert again.simulated_runs == 0 and again.cache_hits > 0
    assert again.fit.values == c.fit.values


def test_calibrate_refuses_a_key_the_cases_set(write_scenario: Writer) -> None:
    text = textwrap.dedent(SCENARIO) + '\n[[cases]]\nlabel = "1"\nset = { "controller.consensus_smoothing" = 0.5 }\n'
    path = write_scenario(text, "cases.toml")
    targets = [ThesisValue("9.1", str(path), "1", "semi_desired", "1", "x", "max_error", 1.0, "")]
    with pytest.raises(CalibrationError, match="cases\\[0\\]"):
        calibrate(load_sources([str(path)]), targets, [parse_parameter("controller.consensus_smoothing=0.2:2")], compare_scenario)


# --- the command ------------------------------------------------------------------------------------------------------
def test_cli_calibrate_writes_an_includable_overlay(scenario_path: Path, tmp_path: Path) -> None:
    targets = _synthetic_targets(scenario_path, {"controller.consensus_smoothing": 0.5})
    csv_path = tmp_path / "tables.csv"
    with csv_path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TABLE_COLUMNS)
        w.writerows([[t.table, t.scenario, t.case, t.scheme, t.agent, t.dof, t.metric, t.value, t.note] for t in targets])
    out = tmp_path / "out"
    args = ["calibrate", "--targets", str(csv_path), "-p", "controller.consensus_smoothing=0.2:2:log", "--cv", "none"]
    res = CliRunner().invoke(app, [*args, "-o", str(out), "-q"])
    assert res.exit_code == 0, res.output
    assert {"overlay.toml", "calibration.csv", "calibration.md"} <= {p.name for p in out.iterdir()}
    fitted = load_scenario(scenario_path, overlays=[str(out / "overlay.toml")]).spec.controller.consensus_smoothing
    assert math.isclose(fitted, 0.5, rel_tol=0.01)
    bad = CliRunner().invoke(app, ["calibrate", "--targets", str(csv_path), "-p", "controller.lambda1=3:1", "-o", str(out)])
    assert bad.exit_code == 2 and "lower bound" in bad.output

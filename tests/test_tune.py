"""`shoal tune`: objective and range syntax, the scenario set, batched evaluation, the searches, outputs, resume, replay."""

from __future__ import annotations

import json
import math
import shlex
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import shoal.study.tune as tune_mod
from shoal.cli.main import app
from shoal.scenarios.loader import load_raw, load_scenario, read_overlay
from shoal.study.runner import run_scenario
from shoal.study.sweep import apply_values, parse_assignment
from shoal.study.tune import (
    DEFAULT_MONTE_CARLO,
    DEFAULT_OBJECTIVE,
    Objective,
    TuneError,
    load_tune_sources,
    make_problem,
    parse_bound,
    parse_objective,
    parse_range,
    run_row,
)
from shoal.study.tune_search import knee, pareto_front, search

Writer = Callable[..., Path]
runner = CliRunner()

SCENARIO = """
[scenario]
name = "tune-test"

[simulation]
t_final = 6.0
dt = 0.02

[fleet]
vehicles = ["thesis-model-1", "thesis-model-2", "thesis-model-2"]
initial_eta = [[0.3, 1.0, 1.0], [0.4, 1.2, 0.5], [0.3, 0.1, 1.0]]
initial_nu = "zero"

[graph]
thesis = "G1"
pinned = "all"

[formation]
shape = "polygon"
radius = 4.0

[reference]
x = "9*cos(t/9)"
y = "t/3"
psi = "0"

[controller]
lambda2 = 2.9

[metrics]
steady_window = 1.0

[[schemes]]
id = "semi_desired"

[[schemes]]
id = "centralized"
"""

MC = """
[monte_carlo]
initial_eta = { distribution = "normal", std = [0.3, 0.3, 0.05] }

[monte_carlo.params]
"uncertainty.scale" = { distribution = "uniform", low = 0.5, high = 1.5 }
"""


@pytest.fixture
def scenario(write_scenario: Writer) -> Path:
    return write_scenario(SCENARIO, "tune.toml")


@pytest.fixture
def mc_scenario(write_scenario: Writer) -> Path:
    return write_scenario(SCENARIO + MC, "tune-mc.toml")


def _problem(
    path: Path, draws: int = 2, held_out: int = 1, objectives: list[str] | None = None, first: str = "controller.lambda2"
) -> tune_mod.TuneProblem:
    sources, defaulted = load_tune_sources([str(path)])
    params = [parse_range(f"{first}=1:5"), parse_range("schemes.centralized.controller.consensus_smoothing=0.2:2")]
    objs = [parse_objective(o) for o in objectives or [DEFAULT_OBJECTIVE]]
    return make_problem(sources, params, objs, draws=draws, held_out=held_out, seed=3, defaulted=defaulted)


def _cli(*args: str) -> Any:
    return runner.invoke(app, ["tune", *args])


# --- syntax -----------------------------------------------------------------------------------------------------
def test_parse_objective_forms() -> None:
    o = parse_objective(DEFAULT_OBJECTIVE)
    assert [(t.weight, t.metric, t.component) for t in o.terms] == [
        (1.0, "steady_state_error", "position"),
        (1e-5, "max_abs_control_effort", "position"),
    ]
    assert o.aggregate == "mean" and o.unit == "m"
    w = parse_objective("max_error.heading@worst")
    assert (w.aggregate, w.unit, w.terms[0].component) == ("worst", "rad", "heading")
    c = parse_objective("2*effort.x", aggregate="cvar:0.75")
    assert (c.aggregate, c.level, c.terms[0].metric, c.terms[0].weight) == ("cvar", 0.75, "max_abs_control_effort", 2.0)
    assert parse_objective(c.text).text == c.text


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("overshoot", "not a metric"),
        ("steady_state_error.z", "component"),
        ("steady_state_error.position + max_error.heading", "never added"),
        ("abc*max_error", "not a weight"),
        ("max_error@median", "mean, worst or cvar"),
        ("max_error@cvar1.5", "between 0 and 1"),
    ],
)
def test_parse_objective_rejects(text: str, match: str) -> None:
    with pytest.raises(TuneError, match=match):
        parse_objective(text)


def test_aggregates() -> None:
    v = np.array([1.0, 2.0, 3.0, 10.0])
    base = parse_objective("max_error").terms
    assert Objective(base, "mean").aggregate_values(v) == 4.0
    assert Objective(base, "worst").aggregate_values(v) == 10.0
    assert Objective(base, "cvar", 0.75).aggregate_values(v) == 10.0  # the worst quarter
    assert Objective(base, "cvar", 0.5).aggregate_values(v) == 6.5  # the worst half


def test_parse_range_and_bound() -> None:
    p = parse_range("controller.lambda1=0.5:4:log")
    assert (p.low, p.high, p.log) == (0.5, 4.0, True)
    for text, match in [
        ("controller.lambda1=4:1", "lower bound must be below"),
        ("controller.lambda1=1,2", "numeric ranges"),
        ("controller.lambdaX=1:2", "lambdaX"),
    ]:
        with pytest.raises(TuneError, match=match):
            parse_range(text)
    b = parse_bound("max_error.position<=5")
    assert b.holds({"max_error.x": 1.0, "max_error.position": 4.0}) and not b.holds({"max_error.position": 6.0})
    assert not b.holds({})  # undefined: outside
    with pytest.raises(TuneError, match="--bound"):
        parse_bound("max_error.position")


def test_pareto_and_knee() -> None:
    pts = [(1.0, 5.0), (2.0, 2.0), (5.0, 1.0), (3.0, 3.0), (1.0, 6.0)]
    assert pareto_front(pts) == [0, 1, 2]
    assert knee([pts[i] for i in (0, 1, 2)]) == 1


# --- the scenario set and evaluation ------------------------------------------------------------------------------
def test_scenario_set_default_draws(scenario: Path) -> None:
    prob = _problem(scenario, draws=2, held_out=2)
    assert prob.defaulted == (str(scenario),)
    assert prob.sources[str(scenario)].raw["monte_carlo"] == DEFAULT_MONTE_CARLO
    assert [s.split for s in prob.samples] == ["tune", "tune", "held_out", "held_out"]
    assert len({s.seed for s in prob.samples}) == 4
    assert prob.baseline == {"controller.lambda2": 2.9, "schemes.centralized.controller.consensus_smoothing": 1.0}


def test_scenario_set_draws_monte_carlo(mc_scenario: Path) -> None:
    prob = _problem(mc_scenario, draws=2, held_out=1)
    assert prob.defaulted == ()
    scales = [s.values["uncertainty.scale"] for s in prob.samples]
    assert len(set(scales)) == 3 and all(0.5 <= x <= 1.5 for x in scales)


def test_one_batch_per_population_and_cache(scenario: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    real = tune_mod.execute_outcomes

    def counting(tasks: Any, *args: Any) -> Any:
        calls.append(len(tasks))
        return real(tasks, *args)

    monkeypatch.setattr(tune_mod, "execute_outcomes", counting)
    prob = _problem(scenario)
    pts = [{"controller.lambda2": 1.5, "schemes.centralized.controller.consensus_smoothing": 0.4},
           {"controller.lambda2": 4.0, "schemes.centralized.controller.consensus_smoothing": 1.5}]  # fmt: skip
    rows = prob.evaluate(pts, prob.split("tune"))
    assert calls == [4]  # 2 candidates x 2 draws in one call (each task runs both schemes)
    assert [len(r) for r in rows] == [4, 4]
    a = {(r["draw"], r["scheme"]): r["steady_state_error.position"] for r in rows[0]}
    b = {(r["draw"], r["scheme"]): r["steady_state_error.position"] for r in rows[1]}
    assert all(a[k] != b[k] for k in a)  # each candidate ran with its own gains
    prob.evaluate(pts, prob.split("tune"))
    assert calls == [4]  # the second time from the cache


def test_evaluation_matches_a_plain_run(scenario: Path) -> None:
    """The batched evaluation of a candidate equals `shoal run` of that draw with the candidate's values."""
    from shoal.study.tune_outputs import draw_raw, set_options

    prob = _problem(scenario, draws=1, held_out=1)
    values = {"controller.lambda2": 2.2, "schemes.centralized.controller.consensus_smoothing": 0.9}
    held = prob.split("held_out")
    rows = prob.evaluate([values], held)[0]
    raw = draw_raw(prob, held[0])
    sets = dict(parse_assignment(shlex.split(o)[1]) for o in set_options(prob, raw, values))
    assert "schemes[1].controller.consensus_smoothing" in sets
    replay, _ = apply_values(raw, sets)
    outs = {o.scheme: run_row(o) for o in run_scenario(load_raw(replay, str(scenario)))}
    for r in rows:
        assert math.isclose(r["steady_state_error.position"], outs[r["scheme"]]["steady_state_error.position"], rel_tol=1e-9)
        assert math.isclose(r["max_error.psi"], outs[r["scheme"]]["max_error.psi"], rel_tol=1e-9)


def test_saturation_share(scenario: Path) -> None:
    """saturation: the share of the run each actuator is commanded past fault_model.limits (tighter: more)."""
    shares = []
    for lim in (400.0, 40.0):
        sets = [f"fault_model.limits=[[-{lim}, {lim}], [-{lim}, {lim}], [-{lim / 4}, {lim / 4}]]"]
        sources, _ = load_tune_sources([str(scenario)], sets=sets)
        prob = make_problem(
            sources, [parse_range("controller.lambda2=1:5")], [parse_objective("saturation.position")],
            [parse_bound("saturation.heading<=1")], draws=1, held_out=1,
        )  # fmt: skip
        rows = prob.evaluate([prob.baseline], prob.split("tune"))[0]
        shares.append([r["saturation.position"] for r in rows])
        assert all(0.0 <= v <= 1.0 for v in shares[-1])
        assert tune_mod.score(rows, prob.objectives, prob.bounds).feasible
    assert all(b > a for a, b in zip(*shares, strict=True)) and max(shares[1]) > 0
    with pytest.raises(TuneError, match="no actuator limits"):
        make_problem(*load_tune_sources([str(scenario)])[:1], [parse_range("controller.lambda2=1:5")],
                     [parse_objective("saturation.x")])  # fmt: skip


@pytest.mark.parametrize("method", ["cma", "de"])
def test_single_objective_search_improves(scenario: Path, method: str) -> None:
    prob = _problem(scenario, draws=1, held_out=1)
    res = search(prob, method=method, population=6, generations=3, seed=1)
    assert res.generations == 3 and len(res.eval_s) == 3
    base = prob.evaluate([prob.baseline], prob.split("tune"))[0]
    base_cost = tune_mod.score(base, prob.objectives, prob.bounds).values[0]
    assert res.chosen.score.feasible and res.chosen.score.values[0] <= base_cost + 1e-12
    if method == "cma":  # the scenario's own values are a member of the first population
        assert any(c.generation == 0 and c.values == pytest.approx(prob.baseline) for c in res.candidates)


def test_per_scheme_search_in_lockstep(scenario: Path) -> None:
    """Every key per scheme: one optimiser per scheme, one batch per generation, each scheme's best combined."""
    prob = _problem(scenario, draws=1, held_out=1, first="schemes.semi_desired.controller.lambda2")
    assert tune_mod.scheme_groups(prob.params) == {"semi_desired": [0], "centralized": [1]}
    res = search(prob, population=4, generations=2, seed=2)
    assert res.per_scheme and res.chosen is res.candidates[-1] and len(res.candidates) == 9
    keys = ("schemes.semi_desired.controller.lambda2", "schemes.centralized.controller.consensus_smoothing")
    for sc, key in zip(("semi_desired", "centralized"), keys, strict=True):
        best = min(res.candidates[:-1], key=lambda c: c.score.scheme_score(sc).values[0])
        assert res.chosen.values[key] == best.values[key]
        # a scheme's runs depend on its own keys only: the combination scores what its best member scored
        assert math.isclose(res.chosen.score.scheme_score(sc).values[0], best.score.scheme_score(sc).values[0], rel_tol=1e-12)


# --- the command --------------------------------------------------------------------------------------------------
ARGS = ["-p", "controller.lambda2=1:5", "--set", "simulation.t_final=4", "--population", "4", "--draws", "1", "--held-out", "2"]


def _one_line_error(result: Any, option: str) -> None:
    assert result.exit_code == 2, result.output
    err = result.stderr.strip()
    assert len(err.splitlines()) == 1 and option in err and "Traceback" not in result.output


@pytest.mark.parametrize(
    ("extra", "option"),
    [
        (["-p", "controller.lambda1=3:1"], "--param"),
        (["-p", "uncertainty.frame=0:1"], "not numeric"),
        (["-p", "controller.lambda1=1:2", "--objective", "overshoot"], "--objective"),
        (["-p", "controller.lambda1=1:2", "--aggregate", "median"], "--aggregate"),
        (["-p", "controller.lambda1=1:2", "--method", "cma", "--objective", "max_error", "--objective", "max_error.heading"],
         "--method"),
        (["-p", "controller.lambda1=1:2", "--schemes", "nope"], "--schemes"),
        (["-p", "controller.lambda1=1:2", "--held-out", "0"], "--held-out"),
        (["-p", "schemes.nope.controller.lambda1=1:2"], "no scenario runs the scheme"),
    ],
)  # fmt: skip
def test_bad_input_exit_2(scenario: Path, tmp_path: Path, extra: list[str], option: str) -> None:
    _one_line_error(_cli(str(scenario), *extra, "--out", str(tmp_path / "o")), option)


def test_multi_objective_without_pymoo(scenario: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "pymoo" else real(name, *a))
    r = _cli(
        str(scenario), "-p", "controller.lambda2=1:5", "--objective", "max_error", "--objective", "effort", "--out", str(tmp_path)
    )
    _one_line_error(r, "tune")
    assert "install" in r.stderr


def test_no_feasible_exit_3(scenario: Path, tmp_path: Path) -> None:
    r = _cli(str(scenario), *ARGS, "--generations", "1", "--bound", "max_error.position<=0.0001", "--out", str(tmp_path / "o"))
    assert r.exit_code == 3, r.output
    assert "none of the 4 candidates was feasible" in r.stderr and "narrow the ranges" in r.stderr


def test_tune_end_to_end_and_resume(scenario: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    r1 = _cli(str(scenario), *ARGS, "--generations", "1", "--out", str(out), "-q")
    assert r1.exit_code == 0, r1.output
    first = pd.read_parquet(out / "candidates.parquet")
    # a longer search in the same directory replays generation 1 from the stored runs and goes on
    r2 = _cli(str(scenario), *ARGS, "--generations", "3", "--out", str(out))
    assert r2.exit_code == 0, r2.output
    assert "stored runs read back" in r2.output
    cands = pd.read_parquet(out / "candidates.parquet")
    assert len(cands) == 12 and sorted(set(cands["generation"])) == [0, 1, 2] and cands["chosen"].sum() == 1
    pd.testing.assert_frame_equal(
        cands[cands.generation == 0].reset_index(drop=True)[first.columns[:4]], first[first.columns[:4]]
    )
    meta = json.loads((out / "tune.json").read_text())
    chosen = meta["chosen"]
    best = cands.loc[cands[meta["objectives"][0]].idxmin()]
    assert math.isclose(best["controller.lambda2"], chosen["controller.lambda2"])
    # the overlay is a calibrate-style overlay any scenario includes
    ov, _ = read_overlay(str(out / "overlay.toml"))
    assert ov["controller"]["lambda2"] == pytest.approx(chosen["controller.lambda2"])
    including = scenario.parent / "including.toml"
    including.write_text(f"include = [{json.dumps(str(out / 'overlay.toml'))}]\n" + scenario.read_text())
    assert load_scenario(including).spec.controller.lambda2 == pytest.approx(chosen["controller.lambda2"])
    comp = pd.read_csv(out / "comparison.csv")
    held = comp[comp["set"] == "held_out"]
    assert set(held["scheme"]) == {"semi_desired", "centralized"}
    assert {"steady_state_error", "max_error", "max_abs_control_effort"} <= set(held["metric"])
    assert (out / "figures" / "convergence.png").stat().st_size > 1000
    assert "data:image/png;base64" in (out / "report.html").read_text()
    replay = (out / "replay.txt").read_text()
    assert replay.count("shoal run ") == 4 and "--set controller.lambda2=" in replay
    assert len(list((out / "heldout").glob("*.toml"))) == 2
    # another tune in the same directory is refused
    r3 = _cli(str(scenario), *ARGS, "--seed", "9", "--out", str(out))
    _one_line_error(r3, "--out")


def test_interrupt_keeps_runs_and_resumes(scenario: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "i"
    real = tune_mod.execute_outcomes
    calls: list[int] = []

    def interrupted(tasks: Any, *args: Any) -> Any:
        calls.append(len(tasks))
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(tasks, *args)

    monkeypatch.setattr(tune_mod, "execute_outcomes", interrupted)
    r1 = _cli(str(scenario), *ARGS, "--generations", "3", "--out", str(out), "-q")
    assert r1.exit_code == 130 and "run the same command again" in r1.output
    stored = pd.concat([pd.read_parquet(p) for p in (out / "runs").glob("part-*.parquet")])
    assert len(stored) == calls[0] * 2  # generation 1: every (candidate, draw), both schemes
    calls.clear()
    monkeypatch.setattr(tune_mod, "execute_outcomes", real)
    r2 = _cli(str(scenario), *ARGS, "--generations", "3", "--out", str(out))
    assert r2.exit_code == 0 and f"{len(stored)} stored runs read back" in r2.output


def test_pareto_front_nsga2(scenario: Path, tmp_path: Path) -> None:
    pytest.importorskip("pymoo")
    out = tmp_path / "p"
    r = _cli(
        str(scenario), *ARGS, "--generations", "2", "--objective", "steady_state_error.position",
        "--objective", "effort.position@worst", "--out", str(out), "-q",
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    cands = pd.read_parquet(out / "candidates.parquet")
    assert cands["pareto"].any() and cands.loc[cands["chosen"], "pareto"].all()
    assert (out / "figures" / "pareto.png").is_file()
    assert json.loads((out / "tune.json").read_text())["method"] == "nsga2"

"""Monte-Carlo studies of a path-following scenario (``shoal sweep PATH --monte-carlo N``): the draws' seeds, the
store's rows against single runs, resuming after an interrupt, processes against this process, the summary, and
bad input."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomli_w
from typer.testing import CliRunner

from shoal.cli.main import app
from shoal.errors import ScenarioError
from shoal.io.store import SweepStore
from shoal.scenarios.path_section import build_path_scenario
from shoal.study import path_sweep
from shoal.study.path_following import run_path_following
from shoal.study.path_outputs import metric_rows
from shoal.study.sweep import SweepError, summary_tables

runner = CliRunner()

#: A lossy acoustic network: the draws differ by its seed.
ACOUSTIC = {"model": "acoustic", "delay": 0.5, "loss": 0.3, "broadcast_period": 1.0, "hold": "extrapolate", "seed": 3}


@pytest.fixture(scope="module")
def sweep_raw(path_scenario_raw: Callable[..., dict[str, Any]]) -> Callable[..., dict[str, Any]]:
    """Three REMUS 100 for 20 s on the shared straight path."""
    return lambda **kw: path_scenario_raw(depth=2, t_final=20.0, record_every=10, **kw)


def _values(store: Path) -> Any:
    res = SweepStore.open(store).results()
    return res.sort_values(["run_id", "agent", "dof", "metric"]).reset_index(drop=True)


def test_each_draw_is_the_scenario_run_with_its_seeds(sweep_raw: Callable[..., dict[str, Any]], tmp_path: Path) -> None:
    sc = build_path_scenario(sweep_raw(network=ACOUSTIC, sensing6={}), "test")
    plan = path_sweep.plan_path_sweep(sc, 3, 7)
    assert plan.keys == ("network.seed", "path_following.sensing_seed")
    assert len({d.values["network.seed"] for d in plan.draws}) == 3  # every draw its own network and sensors
    assert path_sweep.plan_path_sweep(sc, 3, 7).draws == plan.draws  # the same root seed, the same draws
    report = path_sweep.run_path_sweep(plan, tmp_path / "st")
    assert (report.n_runs, report.executed, report.status_counts) == (3, 3, {"ok": 3})
    res = _values(tmp_path / "st")
    # draw 1 against a single run of the scenario with its seeds
    d = plan.draws[1]
    raw = sweep_raw(network={**ACOUSTIC, "seed": d.values["network.seed"]}, sensing6={},
                    sensing_seed=d.values["path_following.sensing_seed"])  # fmt: skip
    single = {(r["agent"] if r["agent"] != "fleet" else "team", r["dof"], r["metric"]): r["value"]
              for r in metric_rows(run_path_following(build_path_scenario(raw, "single")))}  # fmt: skip
    mine = res[res["run_id"] == 1]
    assert len(mine) == len(single)
    for _, row in mine.iterrows():
        assert row["value"] == pytest.approx(single[(row["agent"], row["dof"], row["metric"])], rel=0, abs=0, nan_ok=True)
    # the draws differ: the network and the sensors' noise are the only randomness, and they are drawn
    rms = res[(res["agent"] == "team") & (res["metric"] == "position_estimation_rms")]["value"].to_numpy()
    assert np.unique(rms).size == 3
    _, stats, _ = summary_tables(tmp_path / "st")
    row = stats[(stats["metric"] == "cross_track_rms")].iloc[0]
    assert row["unit"] == "m" and row["n"] == 3
    assert stats[stats["metric"] == "heading_estimation_rms"].iloc[0]["unit"] == "deg"


def test_an_interrupted_sweep_resumes_to_the_same_store(
    sweep_raw: Callable[..., dict[str, Any]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sc = build_path_scenario(sweep_raw(network=ACOUSTIC), "test")
    plan = path_sweep.plan_path_sweep(sc, 3, 1)
    whole = path_sweep.run_path_sweep(plan, tmp_path / "whole")
    assert whole.status_counts == {"ok": 3}
    real, calls = path_sweep.run_path_draw, []

    def interrupted(scenario: Any, draw: Any) -> Any:
        calls.append(draw.run_id)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(scenario, draw)

    monkeypatch.setattr(path_sweep, "run_path_draw", interrupted)
    with pytest.raises(KeyboardInterrupt):
        path_sweep.run_path_sweep(plan, tmp_path / "cut")
    assert SweepStore.open(tmp_path / "cut").finished_run_ids() == {0}  # the finished draw is kept
    monkeypatch.setattr(path_sweep, "run_path_draw", real)
    again = path_sweep.run_path_sweep(plan, tmp_path / "cut")
    assert (again.skipped, again.executed) == (1, 2)
    assert _values(tmp_path / "cut").equals(_values(tmp_path / "whole"))
    # processes give the numbers of this process
    two = path_sweep.run_path_sweep(plan, tmp_path / "two", workers=2)
    assert two.status_counts == {"ok": 3}
    assert _values(tmp_path / "two").equals(_values(tmp_path / "whole"))


def test_the_cli_sweeps_a_path_scenario_and_refuses_what_it_cannot(
    sweep_raw: Callable[..., dict[str, Any]], tmp_path: Path
) -> None:
    f = tmp_path / "pf.toml"
    f.write_text(tomli_w.dumps(sweep_raw(network=ACOUSTIC)), encoding="utf-8")
    res = runner.invoke(app, ["sweep", str(f), "--monte-carlo", "2", "--out", str(tmp_path / "st"), "-q"])
    assert res.exit_code == 0, res.output
    assert "2 runs (0 already in the store, 2 run now): 2 ok" in res.output
    res = runner.invoke(app, ["sweep", str(f), "--monte-carlo", "2", "--out", str(tmp_path / "st"), "-q"])
    assert res.exit_code == 0 and "2 already in the store, 0 run now" in res.output
    res = runner.invoke(app, ["sweep", "--summary", str(tmp_path / "st")])
    assert res.exit_code == 0 and "cross_track_rms (y_e; m)" in res.output, res.output
    res = runner.invoke(app, ["report", str(tmp_path / "st")])  # the sweep's page reads the path metrics' units
    assert res.exit_code == 0, res.output
    assert "cross_track_rms (y_e: m)" in (tmp_path / "st" / "report.html").read_text(encoding="utf-8")
    # a different command on the same store is refused, not mixed in
    res = runner.invoke(app, ["sweep", str(f), "--monte-carlo", "3", "--out", str(tmp_path / "st"), "-q"])
    assert res.exit_code == 2 and "different command" in res.output
    for extra, what in ((["--cluster", "tcp://127.0.0.1:1"], "--cluster"), (["--chunk-size", "2"], "--chunk-size")):
        res = runner.invoke(app, ["sweep", str(f), "--monte-carlo", "2", *extra, "--out", str(tmp_path / "x")])
        assert res.exit_code == 2 and what in res.output and "Traceback" not in res.output
    ideal = tmp_path / "ideal.toml"
    ideal.write_text(tomli_w.dumps(sweep_raw()), encoding="utf-8")
    with pytest.raises(SweepError, match="has neither"):
        path_sweep.plan_path_sweep(build_path_scenario(sweep_raw(), "ideal"), 2, 0)
    res = runner.invoke(app, ["sweep", str(ideal), "--monte-carlo", "2", "--out", str(tmp_path / "y")])
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert res.exit_code == 2 and len(lines) == 1 and "has neither" in lines[0], res.output


def test_a_grid_compares_its_points_on_the_same_draws(sweep_raw: Callable[..., dict[str, Any]], tmp_path: Path) -> None:
    """``--grid path_following.speed=1.2,1.8`` x 2 draws: four runs; draw ``i`` gives both points the same seeds, each
    run equals a single run of its point with its seeds; the summary groups by the grid key; a bad grid key is named."""
    sc = build_path_scenario(sweep_raw(network=ACOUSTIC), "test")
    plan = path_sweep.plan_path_sweep(sc, 2, 5, ["path_following.speed=1.2,1.8"])
    assert [(d.run_id, d.params["path_following.speed"]) for d in plan.draws] == [(0, 1.2), (1, 1.2), (2, 1.8), (3, 1.8)]
    assert plan.draws[0].values == plan.draws[2].values and plan.draws[1].values == plan.draws[3].values
    assert plan.draws[0].values != plan.draws[1].values
    path_sweep.run_path_sweep(plan, tmp_path / "g")
    res = _values(tmp_path / "g")
    d = plan.draws[3]
    raw = sweep_raw(network={**ACOUSTIC, "seed": d.values["network.seed"]}, speed=1.8)
    single = run_path_following(build_path_scenario(raw, "single"))
    ref = {r["metric"]: r["value"] for r in metric_rows(single) if r["agent"] == "1" and r["dof"] == "s"}
    mine = res[(res["run_id"] == 3) & (res["agent"] == "1") & (res["dof"] == "s")]
    assert {m: v for m, v in zip(mine["metric"], mine["value"], strict=True)} == ref
    assert set(res["path_following.speed"]) == {1.2, 1.8}
    _, stats, _ = summary_tables(tmp_path / "g")
    rows = stats[stats["metric"] == "leader_progress_error_rms"]
    assert sorted(rows["path_following.speed"]) == [1.2, 1.8] and set(rows["n"]) == {2}
    # a grid without draws: each point once, on the scenario's own seeds
    once = path_sweep.plan_path_sweep(sc, 0, 0, ["path_following.speed=1.2,1.8"])
    assert [d.seed for d in once.draws] == [None, None] and once.keys == ()
    with pytest.raises(ScenarioError, match=r"path_following\.speeed: unknown key"):
        path_sweep.plan_path_sweep(sc, 2, 5, ["path_following.speeed=1,2"])
    with pytest.raises(SweepError, match=r"--grid network\.seed: every Monte-Carlo draw sets it"):
        path_sweep.plan_path_sweep(sc, 2, 5, ["network.seed=1,2"])

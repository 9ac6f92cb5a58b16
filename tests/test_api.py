"""The Python API (``shoal.load``/``with_values``/``run``/``write``) and ``shoal run --set``."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import shoal
from shoal.cli.main import app
from shoal.study.sweep import SweepError

runner = CliRunner()
SHORT = {"simulation.t_final": 2, "metrics.steady_window": 0.5}


def _metrics(path: Path) -> dict[tuple[str, ...], float]:
    with path.open(newline="", encoding="utf-8") as fh:
        return {(r["case"], r["scheme"], r["agent"], r["dof"], r["metric"]): float(r["value"]) for r in csv.DictReader(fh)}


def test_the_package_names_its_api_and_imports_lazily() -> None:
    for name in ("load", "run", "Scenario", "Results", "scenarios", "set_options"):
        assert name in dir(shoal)
        assert getattr(shoal, name).__doc__
    code = "import sys, shoal; print(sorted(m for m in ('numpy', 'shoal.api', 'numba') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = shoal.nope  # type: ignore[attr-defined]


def test_with_values_returns_a_changed_copy() -> None:
    base = shoal.load("thesis/3.7.2")
    before = base.get("controller.consensus_smoothing")
    assert before != 0.5
    s = base.with_values({"controller.consensus_smoothing": 0.5}).with_values({"controller.lambda1": 3.0})
    assert s.get("controller.consensus_smoothing") == 0.5
    assert s.get("controller.lambda1") == 3.0
    assert s.values == {"controller.consensus_smoothing": 0.5, "controller.lambda1": 3.0}
    assert base.get("controller.consensus_smoothing") == before and base.values == {}


def test_a_set_key_wins_over_the_cases_own_value() -> None:
    base = shoal.load("thesis/3.7.4.1")
    before = {c.spec.simulation.t_final for c in base.loaded.cases}
    s = base.with_values({"simulation.t_final": 7.5, "metrics.steady_window": 2.0})
    assert {c.spec.simulation.t_final for c in s.loaded.cases} == {7.5} != before


@pytest.mark.parametrize(
    ("values", "needle"),
    [
        ({"controller.lamda1": 2}, "unknown key 'lamda1' in the controller table; its keys are: alpha1, "),
        ({"simulation.t_final": -1}, "simulation.t_final=-1: Input should be greater than 0"),
        ({"controller": 1}, "give a key inside a table"),
        ({"cases.x": 1}, "cannot be swept"),
        ({"faults[2].severity": 0.5}, "no 'faults' list to index"),
    ],
)
def test_bad_values_are_named(values: dict[str, object], needle: str) -> None:
    with pytest.raises(SweepError, match=None) as info:
        shoal.load("thesis/3.7.2").with_values(values)
    assert needle in str(info.value)


def test_run_and_write_match_shoal_run_with_set(tmp_path: Path) -> None:
    s = shoal.load("thesis/3.7.2").with_values({**SHORT, "controller.consensus_smoothing": 0.5})
    res = shoal.run(s)
    assert res.ok and len(res) == 3
    assert set(res.team["scheme"]) == {"semi_desired", "centralized", "decentralized"}
    assert list(res.metrics.columns) == ["case", "scheme", "agent", "dof", "metric", "value", "unit"]
    out = res.write(tmp_path / "api", figures=True, report=True)
    names = {p.name for p in out.iterdir()}
    assert {"metrics.csv", "runs.csv", "timeseries.nc", "scenario.toml", "figures", "report.html"} <= names
    assert any((out / "figures").glob("*.png"))

    cli_out = tmp_path / "cli"
    args = ["run", "thesis/3.7.2", "--set", "simulation.t_final=2", "--set", "metrics.steady_window=0.5"]
    args += ["--set", "controller.consensus_smoothing=0.5"]
    result = runner.invoke(app, [*args, "--out", str(cli_out), "--quiet", "--no-figures", "--no-report"])
    assert result.exit_code == 0, result.output
    api, cli = _metrics(out / "metrics.csv"), _metrics(cli_out / "metrics.csv")
    assert api.keys() == cli.keys()
    np.testing.assert_allclose([api[k] for k in api], [cli[k] for k in api], rtol=1e-12, equal_nan=True)
    # scenario.toml is the scenario as run: loading it gives the set values back
    again = shoal.load(out / "scenario.toml")
    assert again.get("controller.consensus_smoothing") == 0.5 and again.get("simulation.t_final") == 2


def test_written_scenario_repeats_the_run(tmp_path: Path) -> None:
    s = shoal.load("thesis/3.7.4.1").with_values({**SHORT, "simulation.t_final": 1, "controller.lambda1": 2.5})
    out = shoal.run(s).write(tmp_path / "a", figures=False, report=False)
    again = shoal.run(shoal.load(out / "scenario.toml")).write(tmp_path / "b", figures=False, report=False)
    assert _metrics(out / "metrics.csv") == _metrics(again / "metrics.csv")


def test_write_to_an_unwritable_place_is_an_output_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x", encoding="utf-8")
    res = shoal.run(shoal.load("thesis/3.7.2").with_values({**SHORT, "simulation.t_final": 1}))
    with pytest.raises(shoal.OutputError, match="cannot write"):
        res.write(blocker / "out", figures=False, report=False)


@pytest.mark.parametrize(
    ("option", "needle"),
    [
        ("controller.lamda1=2", "--set controller.lamda1=2: unknown key 'lamda1' in the controller table; its keys are:"),
        ("controller.lambda1", "expected key=value"),
        ("simulation.t_final=-1", "--set simulation.t_final=-1: Input should be greater than 0"),
        ("simulation.integrator=rk5", "--set simulation.integrator=\"rk5\": Input should be 'rk4', 'heun'"),
        ("controller.lambda1=1.2.3", "--set controller.lambda1: '1.2.3' is not a TOML value"),
    ],
)
def test_run_set_errors_exit_2_with_the_sweeps_message(tmp_path: Path, option: str, needle: str) -> None:
    result = runner.invoke(app, ["run", "thesis/3.7.2", "--set", option, "--out", str(tmp_path), "-q"], env={"COLUMNS": "400"})
    assert result.exit_code == 2, result.output
    assert needle in " ".join(result.output.split())
    assert "Traceback" not in result.output
    if "unknown key" in needle:
        grid = runner.invoke(
            app, ["sweep", "thesis/3.7.2", "--grid", option, "--out", str(tmp_path / "s")], env={"COLUMNS": "400"}
        )
        assert grid.exit_code == 2
        same = " ".join(result.output.split()).replace("--set", "--grid")
        assert " ".join(grid.output.split()) == same


def test_set_options_rejects_a_key_given_twice() -> None:
    with pytest.raises(SweepError, match="given twice"):
        shoal.set_options(["controller.lambda1=2", "controller.lambda1=3"])

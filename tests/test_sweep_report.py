"""The sweep report of a real store: run count as the CLI, metrics against each swept key, integer seeds, own labels."""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import pytest

from shoal.scenarios.loader import parse_toml
from shoal.study.store import SweepStore
from shoal.study.sweep import plan_sweep, run_sweep

pytest.importorskip("pyarrow")
pytest.importorskip("plotly")

SCENARIO = """
[scenario]
name = "test/sweep-report"

[simulation]
t_final = 1.0
dt = 0.02

[metrics]
steady_window = 0.5

[fleet]
vehicles = ["thesis-model-1", "thesis-model-2", "thesis-model-2"]
initial_eta = [[0.3, 1.0, 1.0], [0.4, 1.2, 0.5], [0.3, 0.1, 1.0]]

[graph]
thesis = "G1"

[formation]
shape = "polygon"

[reference]
x = "9*cos(t/9)"
y = "t/3"

[[schemes]]
id = "semi_desired"
label = "Our own semi label"

[[schemes]]
id = "decentralized"
label = "Our own decentral label"

[monte_carlo]
initial_eta = { distribution = "normal", std = [0.5, 0.5, 0.1] }

[monte_carlo.params]
"uncertainty.scale" = { distribution = "uniform", low = 0.5, high = 1.5 }
"""


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    raw = parse_toml(textwrap.dedent(SCENARIO), "report.toml")
    plan = plan_sweep(raw, "report.toml", ["controller.lambda1=1.8,4", "controller.xi1=1,2"], monte_carlo=4, seed=7)
    out = tmp_path_factory.mktemp("sweep") / "store"
    report = run_sweep(plan, out, backend="sequential")
    assert report.n_runs == 16
    return out


def test_report_counts_runs_as_the_cli_does(store: Path) -> None:
    from shoal.report.sweep import write_sweep_report

    html = write_sweep_report(store).read_text(encoding="utf-8")
    assert "16 of 16 runs in the store; 16 with every case and scheme ok" in html
    assert "(32 simulations)" in html  # 16 runs x 2 schemes


def test_report_plots_each_metric_against_each_swept_key(store: Path) -> None:
    from shoal.report.sweep import write_sweep_report

    html = write_sweep_report(store).read_text(encoding="utf-8")
    metrics = SweepStore.open(store).results()["metric"].nunique()  # one figure each, a panel per dof group
    for key in ("controller.lambda1", "controller.xi1", "uncertainty.scale"):
        assert len(re.findall(rf"against {re.escape(key)} \(team RMS over agents; x", html)) == metrics
    assert len(re.findall(r'id="sweep-\d+"', html)) == 3 * metrics
    assert "<h2>max_error (x, y: m, psi: rad)</h2>" in html  # per dof group, never metres with radians
    assert "largest team value): max_error, x, y (m)</h4>" in html and "max_error, psi (rad)</h4>" in html
    assert "settling_time, psi (s)</h4>" in html and "over agents and dofs" not in html
    # statistics per grid point and scheme, not pooled over the grid
    assert "Statistics over the runs of each grid point and scheme" in html


def test_report_shows_seeds_as_integers_and_the_scenarios_labels(store: Path) -> None:
    from shoal.report.sweep import write_sweep_report

    html = write_sweep_report(store).read_text(encoding="utf-8")
    seeds = SweepStore.open(store).runs()["seed"].unique().tolist()
    assert seeds and all(int(s) >= 2**40 for s in seeds)
    worst = html[html.index("Worst") :]
    assert any(f"<td>{int(s)}</td>" in worst for s in seeds)
    assert not re.search(r"\d\.\d{3}e\+1[5-9]", html)  # no seed in exponent notation
    assert "Our own semi label" in html and "Our own decentral label" in html
    assert ">Semi-decentralized<" not in html  # shoal's generic label is not used when the scenario has its own


def test_draws_are_points_grids_are_lines_on_numeric_axes_with_units(store: Path) -> None:
    from shoal.report.sweep import _against_figure, read_sweep_store

    metrics, _, manifest = read_sweep_store(store)
    grid = list(manifest["grid"])
    drawn = _against_figure(metrics, "max_error", "uncertainty.scale", grid, {})
    assert {t.mode for t in drawn.data} == {"markers"}  # random draws are never joined by lines
    assert drawn.layout.xaxis.type == "linear" and drawn.layout.xaxis2.type == "linear"
    assert drawn.layout.yaxis.title.text == "max_error (m)" and drawn.layout.yaxis2.title.text == "max_error (rad)"
    on_grid = _against_figure(metrics, "settling_time", "controller.lambda1", grid, {})
    lines = [t for t in on_grid.data if t.mode == "lines+markers"]
    assert lines and all(sorted(t.x) == list(t.x) == [1.8, 4.0] for t in lines)  # medians of the 4 draws per grid value
    assert on_grid.layout.xaxis.type == "linear" and on_grid.layout.yaxis.title.text == "settling_time (s)"
    assert not on_grid.layout.xaxis.categoryarray
    delay = _against_figure(metrics.assign(**{"fdi.delay": metrics["controller.lambda1"]}), "settling_time", "fdi.delay", [], {})
    assert delay.layout.xaxis.title.text == "fdi.delay (s)"  # the key's unit, from the schema

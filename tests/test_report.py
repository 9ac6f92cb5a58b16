"""The HTML report: self-contained, complete, sortable tables; thesis figure naming; sweep report."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

TINY = """
[scenario]
name = "test/tiny"
title = "tiny report scenario"
description = "three agents, one fault"

[simulation]
t_final = 1.5
dt = 0.01
record_every = 5
engine = "numpy"

[metrics]
steady_window = 0.5

[fleet]
vehicles = ["thesis-model-1", "thesis-model-1", "thesis-model-2"]

[graph]
edges = [[1, 2], [2, 3], [3, 1]]
pinned = [1]

[formation]
shape = "offsets"
offsets = [[6, 0], [-3, 3], [-3, -3]]

[reference]
x = "2*sin(t/8)"
y = "t/3"
psi = "0"

[[faults]]
agent = 2
severity = 0.5
onset = 0.5

[fdi]
delay = 0.25

[ftc]
enabled = true

[[schemes]]
id = "semi_desired"
label = "Semi"

[[schemes]]
id = "decentralized"

[[cases]]
label = "a"

[[cases]]
label = "b"
set = { "simulation.divergence_threshold" = 3.0 }
"""


def external_refs(html: str) -> list[str]:
    """Attributes and CSS urls of the page (outside script bodies) that point at the network."""
    no_scripts = re.sub(r"(<script[^>]*>).*?(</script>)", r"\1\2", html, flags=re.S | re.I)
    refs = re.findall(r"""(?:src|href|data)\s*=\s*["']?\s*(?:https?:)?//[^"' >]*""", no_scripts, re.I)
    refs += re.findall(r"url\(\s*['\"]?(?:https?:)?//[^)]*\)", no_scripts, re.I)
    refs += re.findall(r"<script[^>]*\bsrc\s*=[^>]*>", html, re.I)
    return refs


def make_run_dir(root: Path) -> Path:
    """A tiny run directory: 2 cases x 2 schemes, one fault, case b diverges."""
    from shoal.cli.main import app

    toml = root / "tiny.toml"
    toml.write_text(textwrap.dedent(TINY), encoding="utf-8")
    out = root / "run"
    res = CliRunner().invoke(app, ["run", str(toml), "-o", str(out), "--no-figures", "-q"])
    assert res.exit_code in (0, 3), res.output
    return out


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_run_dir(tmp_path_factory.mktemp("report"))


@pytest.fixture(scope="module")
def report(run_dir: Path) -> str:
    from shoal.report.writer import write_report

    return write_report(run_dir).read_text(encoding="utf-8")


def test_report_is_self_contained(report: str) -> None:
    assert report.startswith("<!DOCTYPE html>")
    # no external resource: no src/href to http(s), no <link> stylesheet, no CDN
    assert external_refs(report) == []
    assert "<link" not in report.lower()
    assert "cdn.plot.ly" not in re.sub(r"<script[^>]*>.*?</script>", "", report, flags=re.S)
    # plotly.js itself is embedded (once) and the figures call it
    assert report.count("Plotly.newPlot") >= 6
    assert len(re.findall(r"<script[^>]*>", report)) >= 3
    assert "window.__shoal_errors" in report and 'id="shoal-errors"' in report.replace("'", '"')


def test_report_content(report: str) -> None:
    # scenario in words: vehicle models, graph picture with leader and pinned agent, offsets, reference, faults, FDI
    assert "thesis-model-1" in report and "thesis-model-2" in report
    assert "<svg" in report and "virtual leader" in report and "(pinned" in report
    assert "2*sin(t/8)" in report
    assert "loss of effectiveness" in report and "severity 50 %" in report
    assert "FDI model" in report and "detected at t_c (s)" in report
    assert "lambda1" in report and "consensus_smoothing" in report and "error_reference" in report
    # one section per case, status flagged for the diverged runs of case b
    assert "id='case-a'" in report and "id='case-b'" in report
    assert "diverged-alert" in report and report.count('class="diverged"') == 2
    # metric tables are sortable and carry numeric sort keys
    assert 'class="sortable"' in report and "data-sort=" in report
    assert "steady_state_error" in report and "max_error_after_fault" in report
    # interactive plots: errors, efforts and paths per case, scheme menu, legend groups per agent
    for kind in ("errors", "efforts", "paths"):
        assert f'id="{kind}-0"' in report and f'id="{kind}-1"' in report
    assert "togglegroup" in report and "all schemes" in report


def test_graph_svg_marks_pinned_and_faulty(run_dir: Path) -> None:
    from shoal.report.data import load_run_dir
    from shoal.report.graph_svg import graph_svg

    rd = load_run_dir(run_dir)
    info = rd.cases["a"]
    assert info.n_agents == 3 and info.fault_onsets() == {2: 0.5}
    svg = graph_svg(info, faulty=[2])
    assert svg.count('class="pin"') == 1  # only agent 1 hears the leader
    assert svg.count('class="edge"') == 3  # directed ring
    assert svg.count('class="agent"') == 3 and "#ffcdd2" in svg  # faulty agent filled red


def test_run_dir_round_trip(run_dir: Path) -> None:
    from shoal.report.data import load_run_dir, outcomes_from_run_dir

    rd = load_run_dir(run_dir)
    assert [r.status for r in rd.runs] == ["ok", "ok", "diverged", "diverged"]
    ok = rd.runs[0]
    t = rd.time(ok)
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.5)
    assert rd.series(ok, "eta").shape == (t.size, 3, 3)
    bad = rd.runs[2]
    assert rd.time(bad).size < t.size  # a diverged run stops early, NaN padding trimmed
    outs = outcomes_from_run_dir(rd)
    assert len(outs) == 4 and outs[0].result.metadata["t_fault"] == 0.5
    np.testing.assert_allclose(outs[0].result.error("formation")[-1], rd.series(ok, "error_formation")[-1])


def test_report_started_before_its_figures_embeds_them(run_dir: Path, tmp_path: Path, report: str) -> None:
    """start_report renders the report first; the call it returns embeds figures/*.png as they are then."""
    import base64
    import shutil

    from shoal.report.writer import start_report

    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    finish = start_report(copy)
    png = b"\x89PNG\r\n\x1a\n drawn after the report was started"
    (copy / "figures").mkdir(exist_ok=True)
    (copy / "figures" / "casea_transient.png").write_bytes(png)
    text = finish().read_text(encoding="utf-8")
    assert base64.b64encode(png).decode() in text and base64.b64encode(png).decode() not in report
    same = re.compile(r"run directory <code>.*?</code> · report written [0-9: -]+")
    assert same.sub("", text.replace(_img_html("casea_transient.png", png), "")) == same.sub("", report)


def _img_html(name: str, png: bytes) -> str:
    from shoal.report.html import _img

    return _img(name, png)


def test_sortable_table_keys_and_escaping() -> None:
    from shoal.report.html import fmt, sortable_table

    html = sortable_table(("name", "value"), [["<b>", 2.5], ["a", float("nan")]], numeric=(False, True))
    assert "&lt;b&gt;" in html and 'data-sort="2.5"' in html and 'data-sort=""' in html
    assert fmt(float("nan")) == "—" and fmt(0.0) == "0" and fmt(1234.5678) == "1235" and fmt(1e-4) == "1.000e-04"


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed (the browser test covers the sorter too)")
def test_sorter_logic_in_node() -> None:
    from shoal.report.assets import SORTER_JS

    script = (
        "var window = {};\n" + SORTER_JS + "\n"
        "var S = window.shoalSort;\n"
        "function cell(v) { return {hasAttribute: function () { return true; }, getAttribute: function () { return v; }}; }\n"
        "var vals = ['10', '9', '', 'abc', '-1', '2.5e1', 'nan'];\n"
        "var up = vals.slice().sort(function (a, b) { return S.compare(S.key(cell(a)), S.key(cell(b)), 1); });\n"
        "var down = vals.slice().sort(function (a, b) { return S.compare(S.key(cell(a)), S.key(cell(b)), -1); });\n"
        "console.log(JSON.stringify([up, down]));\n"
    )
    out = subprocess.run(["node", "-e", script], capture_output=True, text=True, timeout=30, check=True).stdout
    up, down = json.loads(out)
    assert up[:5] == ["-1", "9", "10", "2.5e1", "abc"]  # numbers numerically, then text
    assert down[:5] == ["abc", "2.5e1", "10", "9", "-1"]
    assert set(up[5:]) == set(down[5:]) == {"", "nan"}  # empty / NaN always last


def test_report_cli(run_dir: Path, tmp_path: Path) -> None:
    import typer

    from shoal.cli.report_cmd import register

    app = typer.Typer()
    register(app)
    out = tmp_path / "r.html"
    res = CliRunner().invoke(app, ["report", str(run_dir), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.is_file() and out.stat().st_size > 1_000_000  # plotly.js embedded
    res = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 2 and "scenario.toml" in res.output


@pytest.mark.parametrize("keep", [20, 3000])  # cut in the header; cut in the data
def test_a_truncated_timeseries_is_a_one_line_error(run_dir: Path, tmp_path: Path, keep: int) -> None:
    import typer

    from shoal.cli.report_cmd import register
    from shoal.errors import ScenarioError
    from shoal.report.data import load_run_dir

    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken)
    nc = broken / "timeseries.nc"
    nc.write_bytes(nc.read_bytes()[:keep])
    with pytest.raises(ScenarioError, match=r"timeseries\.nc: cannot read it .*rerun the scenario"):
        load_run_dir(broken)
    app = typer.Typer()
    register(app)
    res = CliRunner().invoke(app, ["report", str(broken), "--out", str(tmp_path / "r.html")])
    assert res.exit_code == 2 and "timeseries.nc: cannot read it" in res.output and "Traceback" not in res.output


def test_thesis_figure_naming() -> None:
    from shoal.report.thesis_figures import THESIS_FIGURES

    numbers = [f.number for f in THESIS_FIGURES]
    expected = [f"3.{k}" for k in range(3, 50)] + [f"4.{k}" for k in range(2, 40)]
    assert numbers == expected  # every figure with data, once, in order
    by = {f.number: f for f in THESIS_FIGURES}
    assert by["3.3"].filename == "figure-3.3.png"
    assert by["3.12"].scenario == "thesis/3.7.2" and by["3.12"].agents == (1, 2) and by["3.12"].kind == "errors"
    assert by["3.15"].kind == "efforts" and by["3.15"].agents == (1,)
    assert by["3.22"].kind == "positions_zoom" and by["3.27"].kind == "efforts"
    assert by["3.34"].case == "5" and by["3.34"].agents == (3, 5, 7)
    assert by["3.35"].overlay_cases and by["4.2"].agents == (1, 3, 5) and by["4.7"].case == "6"
    assert by["4.26"].agents == "faulty" and by["4.31"].scenario == "thesis/4.3.3.3"
    assert by["4.38"].agents == "all" and by["4.39"].case == "5"


def test_render_thesis_figures_from_runs(run_dir: Path, tmp_path: Path) -> None:
    from shoal.report.data import outcomes_from_run_dir
    from shoal.report.thesis_figures import THESIS_FIGURES, draw_figure, render_thesis_figures

    outs = outcomes_from_run_dir(run_dir)
    # tiny runs under a thesis name: figures of other scenarios are skipped, missing agents dropped
    spec = next(f for f in THESIS_FIGURES if f.number == "4.26")
    written = render_thesis_figures({"4.3.3.3": [o for o in outs if o.case == "a"]}, tmp_path, numbers=["4.8"])
    assert written == []
    from dataclasses import replace

    p = draw_figure(replace(spec, scenario="test/none", case="a"), outs, tmp_path / spec.filename)
    assert p is not None and p.name == "figure-4.26.png" and p.stat().st_size > 10_000


def test_sweep_report_from_dataframe() -> None:
    from shoal.report.sweep import parameter_columns, render_sweep_report, team_values

    rows = []
    for run_id, gain in enumerate((1.0, 2.0, 4.0)):
        for scheme in ("semi_desired", "centralized"):
            for agent in ("1", "2", "team"):
                for dof in ("x", "y", "psi"):
                    rows.append(
                        {"run_id": run_id, "controller.lambda1": gain, "case": "", "scheme": scheme, "agent": agent,
                         "dof": dof, "metric": "max_error", "value": gain * (2.0 if scheme == "centralized" else 1.0)}
                    )  # fmt: skip
    df = pd.DataFrame(rows)
    assert parameter_columns(df) == ["run_id", "controller.lambda1"]
    team = team_values(df)
    assert len(team) == 12 and team["value"].max() == pytest.approx(8.0)  # per dof group: (x, y) and psi
    assert set(zip(team["dofs"], team["unit"], strict=True)) == {("x, y", "m"), ("psi", "rad")}
    runs = pd.DataFrame([{"run_id": 2, "controller.lambda1": 4.0, "case": "", "scheme": "centralized", "status": "diverged",
                          "t_diverged": 3.2, "message": "boom"}])  # fmt: skip
    html = render_sweep_report(df, runs, title="lambda sweep")
    assert "Worst" in html and "diverged-alert" in html and "Plotly.newPlot" in html
    assert external_refs(html) == []


def test_report_shows_fault_timing_integrals_units_and_headings(report: str) -> None:
    # t_F and t_c marked (lines + labels) in the interactive time series, t_c next to the onset
    assert "t_F = 0.5 s (agent 2)" in report and "t_c = 0.75 s (agent 2)" in report
    # heading arrows along the paths, detection marker on the faulty agent's path
    assert '"symbol":"arrow"' in report and '"angleref":"up"' in report and "detection t_c" in report
    # FDI estimate beside the plant's truth (table) and the FDI figure, drawn although the run had --no-figures
    assert "true f surge at t_c (%)" in report and 'alt="casea_fdi.png"' in report
    # integral indices with units; x & y never pooled with psi in the team table
    assert "IAE, x &amp; y (m s)" in report and "ISE, ψ (rad² s)" in report and "energy, τ_yaw ((N m)² s)" in report
    assert "max_error, x &amp; y (m)" in report and "max_error, ψ (rad)" in report
    assert "settling_time, x &amp; y (s)" in report and "settling_time, ψ (s)" in report and "error unit" in report
    # one name per signal: the body thrust is tau with its dofs and units
    assert "Control effort τ: body-frame thrust" in report and "τ_surge (N)" in report


def test_team_rows_keep_positions_and_heading_apart() -> None:
    from shoal.report.data import MetricRow
    from shoal.report.html import team_rows

    metrics = [
        MetricRow("", "s", a, d, m, v)
        for a in ("1", "2")
        for d, v in (("x", 3.0), ("y", 4.0), ("psi", 0.1))
        for m in ("max_error", "settling_time")
    ]
    headers, rows = team_rows(metrics, "", "u")
    assert headers == [
        "settling_time, x & y (s)",
        "settling_time, ψ (s)",
        "max_error, x & y (m)",
        "max_error, ψ (rad)",
    ]  # METRIC_ORDER
    values = dict(zip(headers, rows[0][1:], strict=True))
    assert values["max_error, x & y (m)"] == pytest.approx(np.sqrt((9 + 16) / 2))
    assert values["max_error, ψ (rad)"] == pytest.approx(0.1)
    # times are not pooled over the dofs either: the heading's settling time stands apart, as in the console
    assert values["settling_time, x & y (s)"] == pytest.approx(np.sqrt((9 + 16) / 2))
    assert values["settling_time, ψ (s)"] == pytest.approx(0.1)


def test_report_file_follows_the_umask(run_dir: Path, tmp_path: Path) -> None:
    import os

    from shoal.report.writer import write_report

    old = os.umask(0o027)
    try:
        path = write_report(run_dir, tmp_path / "r.html")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o640


STUDY = """
[scenario]
name = "test/study"
description = "three agents, three gains"

[simulation]
t_final = 20.0
dt = 0.02
record_every = 5
engine = "numpy"

[fleet]
vehicles = ["thesis-model-1", "thesis-model-1", "thesis-model-2"]
initial_eta = [[1.0, 0.5, 0.2], [-1.0, 2.0, 0.0], [0.5, -1.5, -0.2]]

[graph]
edges = [[1, 2], [2, 3]]
pinned = [1]

[formation]
shape = "polygon"
radius = 3.0

[reference]
x = "t/2"
y = "0"
psi = "0"

[[schemes]]
id = "semi_desired"

[[schemes]]
id = "decentralized"

[[cases]]
label = "gain 1.8"
set = { "controller.lambda1" = 1.8, "controller.xi1" = 2.0 }

[[cases]]
label = "gain 3"
set = { "controller.lambda1" = 3.0, "controller.xi1" = 2.0 }

[[cases]]
label = "gain 6"
set = { "controller.lambda1" = 6.0, "controller.xi1" = 2.0 }
"""


@pytest.fixture(scope="module")
def study_report(tmp_path_factory: pytest.TempPathFactory) -> str:
    from shoal.cli.main import app
    from shoal.report.writer import write_report

    root = tmp_path_factory.mktemp("study")
    toml = root / "study.toml"
    toml.write_text(textwrap.dedent(STUDY), encoding="utf-8")
    res = CliRunner().invoke(app, ["run", str(toml), "-o", str(root / "run"), "--no-figures", "-q"])
    assert res.exit_code == 0, res.output
    return write_report(root / "run").read_text(encoding="utf-8")


def _plot_layouts(html: str, prefix: str) -> dict[str, tuple[list[dict[str, object]], dict[str, object]]]:
    out = {}
    for m in re.finditer(rf'Plotly.newPlot\("({prefix}[^"]*)", (\[.*?\]), (\{{.*?\}}), \{{"displaylogo"', html):
        out[m.group(1)] = (json.loads(m.group(2)), json.loads(m.group(3)))
    return out


def test_a_study_over_one_key_plots_each_metric_against_it_and_folds_the_cases(study_report: str) -> None:
    from shoal.report.study import study_parameter

    assert "Metrics against controller.lambda1" in study_report
    figs = _plot_layouts(study_report, "study-")
    titles = [lay["title"]["text"] for _, lay in figs.values()]  # type: ignore[index]
    assert "max_error, x &amp; y (m)" in titles and "max_error, ψ (rad)" in titles and "settling_time, x &amp; y (s)" in titles
    data, layout = figs["study-0"]
    assert [t["x"] for t in data] == [[1.8, 3.0, 6.0]] * 2  # one line per scheme over the three gains
    assert layout["xaxis"]["ticktext"] == ["gain 1.8", "gain 3", "gain 6"]  # type: ignore[index]
    # every case is a folded section; the nav links open them
    assert study_report.count("<details class='case' id='case-") == 3
    assert "href='#case-gain 3'" in study_report
    # two keys differ: a comparison, not a study
    two = {"cases": [{"label": str(k), "set": {"a.b": k, "a.c": -k}} for k in range(3)]}
    assert study_parameter(two) is None
    assert study_parameter({"cases": [{"label": s, "set": {"a.b": s}} for s in ("x", "y", "z")]}) is None  # not numeric


def test_time_plots_open_on_where_things_happen(study_report: str) -> None:
    from shoal.plots.interactive import FOCUS_SETTLING_FACTOR

    figs = _plot_layouts(study_report, "errors-")
    assert figs
    for _, layout in figs.values():
        lo, hi = layout["xaxis"]["range"]  # type: ignore[index]
        assert lo == 0.0 and 0.0 < hi < 20.0 * 0.8
        buttons = [m for m in layout["updatemenus"] if m.get("type") == "buttons"]  # type: ignore[attr-defined]
        assert [b["label"] for b in buttons[0]["buttons"]][1] == "whole run"
        assert buttons[0]["buttons"][1]["args"] == [{"xaxis.autorange": True}]
    assert FOCUS_SETTLING_FACTOR == 3.0


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
def test_folded_sections_open_from_their_link_and_resize_their_plots_in_node() -> None:
    from shoal.report.assets import DETAILS_JS

    script = (
        "var handlers = {}, docHandlers = {}, resized = [];\n"
        "var section = {tagName: 'DETAILS', open: false, querySelectorAll: function () { return ['p1', 'p2']; }};\n"
        "var window = {addEventListener: function (k, f) { handlers[k] = f; },"
        " Plotly: {Plots: {resize: function (p) { resized.push(p); }}}};\n"
        "var location = {hash: '#case-0.5%20s'};\n"
        "var document = {getElementById: function (id) { return id === 'case-0.5 s' ? section : null; },"
        " addEventListener: function (k, f) { docHandlers[k] = f; }};\n"
        + DETAILS_JS
        + "\nhandlers.load(); var opened = section.open;\n"
        "docHandlers.toggle({target: section});\n"
        "console.log(JSON.stringify([opened, resized]));\n"
    )
    out = subprocess.run(["node", "-e", script], capture_output=True, text=True, timeout=30, check=True).stdout
    assert json.loads(out) == [True, ["p1", "p2"]]

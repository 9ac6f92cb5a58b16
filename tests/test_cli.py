"""The ``shoal`` command line: list, run (outputs, exit codes), invalid input."""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from shoal.cli.main import app
from shoal.metrics import METRIC_NAMES
from shoal.scenarios.loader import bundled_names, load_scenario

Writer = Callable[..., Path]
runner = CliRunner()


def _read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
        return list(reader.fieldnames or []), rows


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory, small_scenario_text: str) -> tuple[Path, Path, object]:
    """Run the small scenario once for the whole module: (scenario file, output dir, click result)."""
    base = tmp_path_factory.mktemp("cli")
    scen = base / "small.toml"
    scen.write_text(small_scenario_text, encoding="utf-8")
    out = base / "out"
    result = runner.invoke(app, ["run", str(scen), "--out", str(out), "--quiet"])
    return scen, out, result


@pytest.mark.parametrize("columns", ["80", "250"])
def test_list_shows_every_bundled_scenario_name_whole(columns: str) -> None:
    result = runner.invoke(app, ["list"], env={"COLUMNS": columns})
    assert result.exit_code == 0, result.output
    for name in bundled_names():
        assert re.search(rf"│ {re.escape(name)} +│", result.output), name  # on one line, not cut or folded


def test_list_for_scripts() -> None:
    res = runner.invoke(app, ["list", "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)["tables"]["scenarios"]["rows"]
    assert [r["name"] for r in rows] == bundled_names()
    assert all(r["description"] for r in rows)
    from shoal.scenarios.verification import verification_names

    assert [r["name"] for r in json.loads(res.stdout)["tables"]["verification"]["rows"]] == verification_names()
    plain = runner.invoke(app, ["list", "--plain"]).stdout.splitlines()
    assert plain[1] == "name\tcases\tschemes\tdescription"
    n = len(bundled_names())
    assert [line.split("\t")[0] for line in plain[2 : 2 + n]] == bundled_names()
    both = runner.invoke(app, ["list", "--plain", "--json"])
    assert both.exit_code == 2 and "Traceback" not in both.output


def test_vehicles_lists_the_catalog() -> None:
    from shoal.vehicles.catalog import get_vehicle, list_vehicles

    res = runner.invoke(app, ["vehicles"], env={"COLUMNS": "80"})
    assert res.exit_code == 0, res.output
    for name in list_vehicles():
        assert re.search(rf"│ {re.escape(name)} +│", res.output), name
    assert "80.03" in res.output  # thesis-model-1's M11, not cut to fit
    data = json.loads(runner.invoke(app, ["vehicles", "--json"]).stdout)
    assert [v["name"] for v in data["vehicles"]] == list(list_vehicles())
    for v in data["vehicles"]:
        assert np.array_equal(np.array(v["mass_matrix"]), get_vehicle(v["name"]).mass_matrix)
        assert v["provenance"]
    by_name = {r["name"]: r for r in data["tables"]["vehicles"]["rows"]}
    assert by_name["cybership2"]["rigid_body_mass"] == 23.8
    assert by_name["thesis-model-1"]["rigid_body_mass"] is None


def test_version() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0
    assert result.output.startswith("shoal ")
    import tomllib

    from shoal.version import __version__

    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]
    assert result.output.split()[1] == __version__ == project["version"]  # one version, the package's


def test_run_exit_code_and_files(small_run: tuple[Path, Path, object]) -> None:
    _, out, result = small_run
    assert result.exit_code == 0, result.output  # type: ignore[attr-defined]
    for f in ("metrics.csv", "runs.csv", "timeseries.nc", "scenario.toml"):
        assert (out / f).is_file(), f
    pngs = sorted((out / "figures").glob("*.png"))
    assert pngs
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_metrics_csv_layout(small_run: tuple[Path, Path, object]) -> None:
    _, out, _ = small_run
    assert (out / "metrics.csv").read_text(encoding="utf-8").splitlines()[0] == "case,scheme,agent,dof,metric,value,unit"
    header, rows = _read_csv(out / "metrics.csv")
    assert header == ["case", "scheme", "agent", "dof", "metric", "value", "unit"]
    units = {(r["metric"], r["dof"]): r["unit"] for r in rows}
    assert units[("max_error", "x")] == "m" and units[("max_error", "psi")] == "rad"
    assert units[("settling_time", "psi")] == "s"
    assert units[("max_abs_control_effort", "y")] == "N" and units[("max_abs_control_effort", "psi")] == "N m"  # tau_body
    assert {r["metric"] for r in rows} == set(METRIC_NAMES)
    assert {r["scheme"] for r in rows} == {"semi_desired", "decentralized"}
    assert {r["dof"] for r in rows} == {"x", "y", "psi"}
    assert {r["agent"] for r in rows} == {"1", "2", "3", "team"}
    # 2 schemes x 4 metrics x (3 agents + team) x 3 dofs
    assert len(rows) == 2 * 4 * 4 * 3
    for r in rows:
        float(r["value"])  # parseable (NaN allowed for a never-settling error)
    # the team row is the RMS over agents of each dof
    for scheme in ("semi_desired", "decentralized"):
        for dof in ("x", "y", "psi"):
            sel = [r for r in rows if r["scheme"] == scheme and r["dof"] == dof and r["metric"] == "max_error"]
            agents = np.array([float(r["value"]) for r in sel if r["agent"] != "team"])
            (team,) = [float(r["value"]) for r in sel if r["agent"] == "team"]
            assert team == pytest.approx(np.sqrt(np.mean(agents**2)))


def test_runs_csv(small_run: tuple[Path, Path, object]) -> None:
    _, out, _ = small_run
    header, rows = _read_csv(out / "runs.csv")
    assert {"case", "scheme", "status", "t_diverged_s", "wall_s"} <= set(header)
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert all(r["t_diverged_s"] == "" for r in rows)


def test_timeseries_netcdf(small_run: tuple[Path, Path, object]) -> None:
    _, out, _ = small_run
    with xr.open_dataset(out / "timeseries.nc", engine="scipy") as ds:
        assert ds["eta"].dims == ("run", "time", "agent", "dof")
        assert ds.sizes["run"] == 2 and ds.sizes["agent"] == 3 and ds.sizes["dof"] == 3
        assert ds.sizes["time"] == 101  # t_final 2 s, dt 0.02, record_every 1
        assert list(ds["scheme"].values) == ["semi_desired", "decentralized"]
        assert list(ds["status"].values) == ["ok", "ok"]
        assert float(ds["time"].values[-1]) == pytest.approx(2.0)
        assert np.all(np.isfinite(ds["eta"].values))
        for var in ("nu", "tau", "z1d", "u", "error_desired", "error_formation", "leader"):
            assert var in ds


def test_resolved_scenario_reloads_and_reproduces_metrics(small_run: tuple[Path, Path, object], tmp_path: Path) -> None:
    _, out, _ = small_run
    resolved = out / "scenario.toml"
    loaded = load_scenario(resolved)
    assert loaded.spec.simulation.t_final == 2.0
    assert [s.id for s in loaded.spec.schemes] == ["semi_desired", "decentralized"]
    out2 = tmp_path / "again"
    result = runner.invoke(app, ["run", str(resolved), "--out", str(out2), "--quiet", "--no-figures"])
    assert result.exit_code == 0, result.output
    assert not (out2 / "figures").exists()
    _, a = _read_csv(out / "metrics.csv")
    _, b = _read_csv(out2 / "metrics.csv")
    assert a == b


def test_run_with_cases(tmp_path: Path, small_scenario_text: str) -> None:
    text = small_scenario_text.replace('[[schemes]]\nid = "decentralized"\n', "") + (
        '\n[[cases]]\nlabel = "slow"\nset = { "controller.lambda1" = 1.0 }\n'
        '\n[[cases]]\nlabel = "fast"\nset = { "controller.lambda1" = 4.0 }\n'
    )
    scen = tmp_path / "cases.toml"
    scen.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(scen), "-o", str(out), "-q", "--no-figures"])
    assert result.exit_code == 0, result.output
    _, rows = _read_csv(out / "metrics.csv")
    assert {r["case"] for r in rows} == {"slow", "fast"}
    # the resolved file keeps the cases
    assert [c.label for c in load_scenario(out / "scenario.toml").cases] == ["slow", "fast"]


@pytest.mark.parametrize(
    ("transform", "key"),
    [
        (lambda s: s.replace("dt = 0.02", "dt = 0.02\ndtt = 1"), "simulation.dtt"),
        (lambda s: s.replace('x = "9*cos(t/9)"', 'x = "__import__(1)"'), "reference.x"),
        (lambda s: s.replace('thesis = "G1"', "edges = [[1, 2]]\npinned = [1]"), "graph"),
        (lambda s: s.replace("[0.3, 1.0, 1.0]", "[nan, 1.0, 1.0]"), "fleet.initial_eta"),
    ],
    ids=["unknown-key", "reference", "unreachable", "nan"],
)
def test_invalid_input_exits_2_with_one_paragraph(
    tmp_path: Path, small_scenario_text: str, transform: Callable[[str], str], key: str
) -> None:
    scen = tmp_path / "broken_input.toml"
    scen.write_text(transform(small_scenario_text), encoding="utf-8")
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(scen), "-o", str(out), "-q"], env={"COLUMNS": "400"})
    assert result.exit_code == 2, result.output
    text = result.output
    assert "Traceback" not in text
    assert "broken_input.toml" in text and key in text
    assert text.strip().startswith("error:")
    assert len([line for line in text.strip().splitlines() if line.strip()]) == 1
    assert not (out / "metrics.csv").exists()


def test_nonexistent_bundled_name_exits_2() -> None:
    result = runner.invoke(app, ["run", "thesis/9.9", "-q"])
    assert result.exit_code == 2
    assert "thesis/9.9" in result.output
    assert "Traceback" not in result.output


def test_diverging_run_exits_3_and_records_status(tmp_path: Path, small_scenario_text: str) -> None:
    text = (
        small_scenario_text.replace("[metrics]", "[controller]\nlambda1 = 400.0\nlambda2 = 400.0\n\n[metrics]")
        .replace("record_every = 1", 'record_every = 1\nintegrator = "euler"')
        .replace("dt = 0.02", "dt = 0.05")
    )
    scen = tmp_path / "diverge.toml"
    scen.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(scen), "-o", str(out), "-q", "--no-figures"])
    assert result.exit_code == 3, result.output
    assert "Traceback" not in result.output
    _, rows = _read_csv(out / "runs.csv")
    assert len(rows) == 2
    for r in rows:
        assert r["status"] == "diverged"
        t_div = float(r["t_diverged_s"])
        assert 0.0 < t_div < 2.0
        assert r["message"]
    header, metric_rows = _read_csv(out / "metrics.csv")
    assert header == ["case", "scheme", "agent", "dof", "metric", "value", "unit"]
    assert metric_rows == []  # diverged runs contribute no metrics
    with xr.open_dataset(out / "timeseries.nc", engine="scipy") as ds:
        assert list(ds["status"].values) == ["diverged", "diverged"]
        assert np.all(np.isfinite(ds["t_diverged"].values))


@pytest.mark.skipif(
    shutil.which("shoal") is None and not Path(sys.executable).with_name("shoal").exists(), reason="console script not installed"
)
def test_console_script_invalid_input(tmp_path: Path, small_scenario_text: str) -> None:
    exe = shutil.which("shoal") or str(Path(sys.executable).with_name("shoal"))
    scen = tmp_path / "typo.toml"
    scen.write_text(small_scenario_text.replace("t_final = 2.0", 't_final = "soon"'), encoding="utf-8")
    proc = subprocess.run([exe, "run", str(scen), "-q", "-o", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stdout + proc.stderr
    assert "typo.toml" in proc.stderr and "simulation.t_final" in proc.stderr


def _unstable_text(small: str, integrator: str) -> str:
    """Unmodelled destabilising uncertainty (the bound the controller sees is zero)."""
    return small.replace(
        'model = "thesis"', 'model = "expression"\ncomponents = ["50*x", "50*y", "0"]\nbounds = ["0", "0", "0"]'
    ).replace("record_every = 1", f'record_every = 1\ndivergence_threshold = 1000.0\nintegrator = "{integrator}"')


def test_unstable_setup_exits_3(tmp_path: Path, small_scenario_text: str) -> None:
    scen = tmp_path / "unstable.toml"
    scen.write_text(_unstable_text(small_scenario_text, "rk4"), encoding="utf-8")
    result = runner.invoke(app, ["run", str(scen), "-o", str(tmp_path / "out"), "-q"])
    assert result.exit_code == 3, result.output
    _, rows = _read_csv(tmp_path / "out" / "runs.csv")
    assert [r["status"] for r in rows] == ["diverged", "diverged"]
    assert all(0.0 < float(r["t_diverged_s"]) < 2.0 for r in rows)


def test_unstable_setup_with_adaptive_integrator_exits_3(tmp_path: Path, small_scenario_text: str) -> None:
    scen = tmp_path / "unstable_adaptive.toml"
    scen.write_text(_unstable_text(small_scenario_text, "DOP853"), encoding="utf-8")
    result = runner.invoke(app, ["run", str(scen), "-o", str(tmp_path / "out"), "-q"])
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert result.exit_code == 3, result.output
    _, rows = _read_csv(tmp_path / "out" / "runs.csv")
    assert [r["status"] for r in rows] == ["diverged", "diverged"]


def _write_small(tmp_path: Path, text: str, name: str = "small.toml") -> Path:
    scen = tmp_path / name
    scen.write_text(text, encoding="utf-8")
    return scen


def test_run_refuses_an_out_with_results_and_force_replaces_them(tmp_path: Path, small_scenario_text: str) -> None:
    scen = _write_small(tmp_path, small_scenario_text)
    out = tmp_path / "out"
    assert runner.invoke(app, ["run", str(scen), "-o", str(out), "-q", "--no-figures"]).exit_code == 0
    before = (out / "metrics.csv").read_bytes()
    (out / "fleet.gif").write_bytes(b"GIF89a old animation")
    (out / "figures").mkdir()
    (out / "figures" / "errors.png").write_bytes(b"old figure")
    (out / "notes.txt").write_text("my notes")
    again = runner.invoke(app, ["run", str(scen), "-o", str(out), "-q", "--no-figures"], env={"COLUMNS": "300"})
    assert again.exit_code == 2, again.output
    assert "already holds results" in again.output and "--force" in again.output and "Traceback" not in again.output
    assert (out / "metrics.csv").read_bytes() == before and (out / "fleet.gif").exists()
    forced = runner.invoke(app, ["run", str(scen), "-o", str(out), "-q", "--no-figures", "--no-report", "--force"])
    assert forced.exit_code == 0, forced.output
    assert not (out / "fleet.gif").exists() and not (out / "figures").exists() and not (out / "report.html").exists()
    assert (out / "notes.txt").read_text() == "my notes"
    assert sorted(p.name for p in out.iterdir()) == ["metrics.csv", "notes.txt", "runs.csv", "scenario.toml", "timeseries.nc"]


def test_run_for_scripts(small_run: tuple[Path, Path, object], tmp_path: Path) -> None:
    scen, _, _ = small_run
    out = tmp_path / "json"
    res = runner.invoke(app, ["run", str(scen), "-o", str(out), "--no-report", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    n_png = len(list((out / "figures").glob("*.png")))
    assert n_png >= 3
    assert data["files"] == ["scenario.toml", "metrics.csv", "runs.csv", "timeseries.nc", f"figures/ ({n_png} PNG)"]
    assert data["runs_finished"] == data["runs_total"] == 2 and data["interrupted"] is False
    pos, head = data["tables"]["position"], data["tables"]["heading"]
    assert {c["key"]: c["unit"] for c in pos["columns"]}["max_error"] == "m"
    assert {c["key"]: c["unit"] for c in head["columns"]}["max_error"] == "rad"
    assert [r["scheme"] for r in pos["rows"]] == ["semi_desired", "decentralized"]
    plain = runner.invoke(app, ["run", str(scen), "-o", str(tmp_path / "plain"), "--no-figures", "--no-report", "--plain"])
    assert plain.exit_code == 0, plain.output
    lines = plain.stdout.splitlines()
    assert lines[0].startswith("# ") and "position x, y" in lines[0]
    assert lines[1].split("\t")[:3] == ["scheme", "status", "settling time (s)"]
    assert "max error (m)" in lines[1].split("\t") and "max |tau| (N)" in lines[1].split("\t")
    assert any(line.startswith("# wrote ") for line in lines)


def test_run_summary_separates_position_and_heading_and_shows_fault_metrics(tmp_path: Path, small_scenario_text: str) -> None:
    text = small_scenario_text.replace("t_final = 2.0", "t_final = 3.0").replace(
        "[metrics]",
        '[[faults]]\nagent = 1\nactuator = ["surge"]\nkind = "loe"\nseverity = 0.5\nonset = 1.0\n\n'
        '[fdi]\nmode = "perfect"\ndelay = 0.2\n\n[metrics]\neffort_signal = "u"',
    )
    scen = _write_small(tmp_path, text, "fault.toml")
    res = runner.invoke(app, ["run", str(scen), "-o", str(tmp_path / "o"), "--no-figures", "--no-report"], env={"COLUMNS": "250"})
    assert res.exit_code == 0, res.output
    out = res.output
    assert "position x, y, team RMS over agents and x, y" in out and "heading psi, team RMS over agents" in out
    for header in ("max error after fault (m)", "recovery time (s)", "max |u| (m/s^2)", "max |u| after fault (rad/s^2)"):
        assert header in out, header
    assert "case" not in out.split("\n")[2]  # no empty column: the scenario has no cases
    _, rows = _read_csv(tmp_path / "o" / "metrics.csv")
    assert {r["unit"] for r in rows if r["metric"] == "max_abs_control_effort"} == {"m/s^2", "rad/s^2"}


def _interrupt_on_call(monkeypatch: pytest.MonkeyPatch, module: object, name: str, call: int) -> None:
    real = getattr(module, name)
    calls = {"n": 0}

    def fake(*args: object, **kwargs: object) -> object:
        calls["n"] += 1
        if calls["n"] == call:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, fake)


def _wrote_line(output: str) -> str:
    (line,) = [line for line in output.splitlines() if line.startswith("wrote ")]
    return line


def test_interrupted_run_lists_exactly_the_files_it_wrote(
    tmp_path: Path, small_scenario_text: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shoal.study.runner as runner_module

    scen = _write_small(tmp_path, small_scenario_text)
    out = tmp_path / "out"
    _interrupt_on_call(monkeypatch, runner_module, "run_built", 2)
    res = runner.invoke(app, ["run", str(scen), "-o", str(out), "-q"], env={"COLUMNS": "300"})
    assert res.exit_code == 130, res.output
    line = _wrote_line(res.output)
    assert line == f"wrote {out}: scenario.toml, metrics.csv, runs.csv, timeseries.nc"
    assert sorted(p.name for p in out.iterdir()) == ["metrics.csv", "runs.csv", "scenario.toml", "timeseries.nc"]
    assert "1 of 2 runs finished and were saved" in res.output


def test_interrupt_while_writing_is_not_reported_as_written(
    tmp_path: Path, small_scenario_text: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shoal.io.outputs as outputs
    import shoal.report.background as background

    scen = _write_small(tmp_path, small_scenario_text)
    out = tmp_path / "out"
    # Ctrl-C in this process while it writes timeseries.nc (no helper: a helper interrupted alone is
    # replaced by this process, which then writes everything)
    monkeypatch.setattr(background, "available_cores", lambda: 1)
    _interrupt_on_call(monkeypatch, outputs, "write_timeseries", 1)
    res = runner.invoke(app, ["run", str(scen), "-o", str(out), "-q"], env={"COLUMNS": "300"})
    assert res.exit_code == 130, res.output
    # the interrupted write is done again (the finished runs' time series), then the command stops: no report
    assert _wrote_line(res.output).startswith(f"wrote {out}: scenario.toml, metrics.csv, runs.csv, timeseries.nc")
    assert (out / "timeseries.nc").exists() and not (out / "report.html").exists()
    assert "report.html" not in _wrote_line(res.output)


def test_sweep_summary_for_scripts(tmp_path: Path, small_scenario_text: str) -> None:
    short = small_scenario_text.replace("t_final = 2.0", "t_final = 0.5").replace("window = 1.0", "window = 0.25")
    scen = _write_small(tmp_path, short)
    store = tmp_path / "store"
    r = runner.invoke(app, ["sweep", str(scen), "--grid", "controller.lambda1=1.8,4", "--out", str(store), "-q", "-j", "1"])
    assert r.exit_code == 0, r.output
    res = runner.invoke(app, ["sweep", "--summary", str(store), "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert data["n_runs"] == data["finished"] == 2 and data["grid"] == {"controller.lambda1": [1.8, 4]}
    stats = data["tables"]["statistics"]["rows"]
    assert {r["metric"] for r in stats} >= {"max_error", "settling_time"}
    assert {r["controller.lambda1"] for r in stats} == {1.8, 4}
    plain = runner.invoke(app, ["sweep", "--summary", str(store), "--plain"])
    assert plain.exit_code == 0 and "\tmean\t" in plain.stdout
    misplaced = runner.invoke(app, ["sweep", str(scen), "--grid", "controller.lambda1=1", "--out", str(tmp_path / "s"), "--json"])
    assert misplaced.exit_code == 2 and "--summary" in misplaced.output


def test_summary_names_the_effort_signal_of_each_case(tmp_path: Path, small_scenario_text: str) -> None:
    text = small_scenario_text.replace('[[schemes]]\nid = "decentralized"\n', "") + (
        '\n[[cases]]\nlabel = "thrust"\nset = { "metrics.effort_signal" = "tau_body" }\n'
        '\n[[cases]]\nlabel = "acceleration"\nset = { "metrics.effort_signal" = "u" }\n'
    )
    scen = _write_small(tmp_path, text, "signals.toml")
    res = runner.invoke(app, ["run", str(scen), "-o", str(tmp_path / "o"), "--no-figures", "--no-report", "--json"])
    assert res.exit_code == 0, res.output
    table = json.loads(res.stdout)["tables"]["position"]
    headers = {c["key"]: c["header"] for c in table["columns"]}
    assert headers["max_abs_control_effort"] == "max |effort|" and headers["effort"] == "effort signal"
    assert [r["effort"] for r in table["rows"]] == ["tau (N)", "u (m/s^2)"]
    _, rows = _read_csv(tmp_path / "o" / "metrics.csv")
    units = {(r["case"], r["dof"]): r["unit"] for r in rows if r["metric"] == "max_abs_control_effort" and r["agent"] == "team"}
    assert units[("thrust", "psi")] == "N m" and units[("acceleration", "psi")] == "rad/s^2"


def test_before_a_cold_compile_the_outputs_are_written_here(
    tmp_path: Path, small_scenario_text: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The output helper is forked before the cold-start check; a cold compile closes it and this process writes all."""
    import os

    import shoal.report.background as background
    from shoal.sim import cold_start

    parent, writers = os.getpid(), []
    real = background.write_parts

    def recorded(*args: object, **kwargs: object) -> None:
        writers.append(os.getpid())
        real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(background, "write_parts", recorded)
    monkeypatch.setattr(cold_start, "cold_start_notice", lambda runs: "compiling the simulation kernel (test) ...")
    scen = _write_small(tmp_path, small_scenario_text)
    out = tmp_path / "out"
    res = runner.invoke(app, ["run", str(scen), "-o", str(out), "-q"], env={"COLUMNS": "300"})
    assert res.exit_code == 0, res.output
    assert "compiling the simulation kernel (test) ..." in res.output
    assert writers == [parent]  # no helper wrote anything
    assert {"timeseries.nc", "report.html", "figures"} <= {p.name for p in out.iterdir()}


def test_interrupt_while_drawing_lists_the_figures_that_exist(
    tmp_path: Path, small_scenario_text: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import shoal.plots.figures as figures

    def one_figure_then_interrupt(outcomes: object, spec: object, out_dir: Path, case: str = "", **_: object) -> list[Path]:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "errors.png").write_bytes(b"\x89PNG\r\n\x1a\n")
        raise KeyboardInterrupt

    monkeypatch.setattr(figures, "plot_case", one_figure_then_interrupt)
    scen = _write_small(tmp_path, small_scenario_text)
    out = tmp_path / "out"
    res = runner.invoke(app, ["run", str(scen), "-o", str(out), "-q"], env={"COLUMNS": "300"})
    assert res.exit_code == 130, res.output
    assert _wrote_line(res.output) == f"wrote {out}: scenario.toml, metrics.csv, runs.csv, timeseries.nc, figures/ (1 PNG)"
    assert not (out / "report.html").exists()


def test_an_option_shared_by_two_commands_keeps_its_brackets_in_both_helps() -> None:
    """The help of a shared option is escaped once, not once per command (``[monte_carlo]`` would become ``\\[monte_carlo]``)."""
    from typing import Annotated

    import typer

    from shoal.cli.common import add_command

    shared = Annotated[bool, typer.Option("--flag", help="Reads the [monte_carlo] section")]

    def first(flag: bool = False) -> None:
        """First."""

    def second(flag: bool = False) -> None:
        """Second."""

    for command in (first, second):
        command.__annotations__ = {"flag": shared, "return": None}  # one option object, as cli.common's aliases
    local = typer.Typer()
    add_command(local, "first", first)
    add_command(local, "second", second)
    for name in ("first", "second"):
        out = runner.invoke(local, [name, "--help"], env={"COLUMNS": "200"}).output
        assert "Reads the [monte_carlo] section" in out, (name, out)


@pytest.mark.parametrize("name", ["thesis/3.7.2", "env/current", "comm/delay"])
def test_export_writes_a_file_that_runs_as_the_bundled_scenario(name: str, tmp_path: Path) -> None:
    from shoal.scenarios.loader import load_scenario

    out = tmp_path / "mine.toml"
    res = runner.invoke(app, ["export", name, "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert load_scenario(str(out)).spec == load_scenario(name).spec  # the same scenario, now a file
    again = runner.invoke(app, ["export", name, "--out", str(out)])
    assert again.exit_code == 2 and "exists" in again.output and "--force" in again.output
    assert runner.invoke(app, ["export", name, "--out", str(out), "--force"]).exit_code == 0


def test_export_defaults_to_the_name_and_suggests_close_names(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert runner.invoke(app, ["export", "thesis/3.7.2"]).exit_code == 0
    assert (tmp_path / "thesis-3.7.2.toml").is_file()
    res = runner.invoke(app, ["export", "thesis/3.72"])
    assert res.exit_code == 2
    assert "did you mean thesis/3.7.2" in res.output and "Traceback" not in res.output
    assert runner.invoke(app, ["export", "nothing/like-it"]).exit_code == 2
    stdout = runner.invoke(app, ["export", "env/current", "--out", "-"])
    assert stdout.exit_code == 0 and 'name = "env/current"' in stdout.output


def test_export_merges_the_includes_of_a_scenario() -> None:
    import tomllib

    from shoal.cli.export_cmd import standalone_text
    from shoal.scenarios import loader

    text = 'include = ["overlays/reading-cv"]\n[scenario]\nname = "x"\n'
    out = standalone_text(text, "thesis/x")
    assert out.startswith("# The bundled scenario thesis/x, exported") and "include" not in tomllib.loads(out)
    assert tomllib.loads(out) == loader.resolve_includes(loader.parse_toml(text, "x"), "x")
    assert "controller" in tomllib.loads(out)  # the overlay's tables are in the file
    plain = '# a comment\n[scenario]\nname = "y"\n'
    assert standalone_text(plain, "y") == plain  # no include: copied as it is, comments kept

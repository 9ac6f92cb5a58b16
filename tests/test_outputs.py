"""Output files and directories: permissions follow the umask, CF attributes, no mixing of results, safe names."""

from __future__ import annotations

import csv
import math
import os
import re
import stat
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from shoal.cli.common import default_out
from shoal.cli.main import app
from shoal.cli.output import Column, TableData, emit, json_value, to_plain, without_empty_columns
from shoal.io.atomic import atomic_write_bytes, atomic_write_text
from shoal.io.outputs import OutputDirError, prepare_output_dir, safe_name, shoal_outputs, unique_dir, write_csv
from shoal.io.tables import metric_label, metric_unit
from shoal.study.tolerance import (
    THESIS_DELAY_LIMITS,
    THESIS_ISOLATION_LIMIT,
    THESIS_SEVERITY_LIMITS,
    Boundary,
    RecoveryCriterion,
    boundaries_markdown,
)

runner = CliRunner()


@pytest.fixture
def umask() -> Iterator[None]:
    """Restore the process umask after a test that changes it."""
    old = os.umask(0o022)
    os.umask(old)
    yield
    os.umask(old)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


# ------------------------------------------------------------------------------------------------ permissions
@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_atomic_writes_follow_the_umask(tmp_path: Path, umask: None, mask: int) -> None:
    from shoal.io.store import _atomic_write_bytes

    os.umask(mask)
    atomic_write_text(tmp_path / "a.txt", "x")
    atomic_write_bytes(tmp_path / "b.bin", b"y", fsync=True)
    _atomic_write_bytes(tmp_path / "c.parquet", b"z")  # the sweep store's parts
    write_csv(tmp_path / "d.csv", [{"a": 1.5}], ["a"])
    for name in ("a.txt", "b.bin", "c.parquet", "d.csv"):
        assert _mode(tmp_path / name) == 0o666 & ~mask, name
    # replacing a file gives the new file the umask's mode too, and leaves no temporary behind
    atomic_write_text(tmp_path / "a.txt", "again")
    assert (tmp_path / "a.txt").read_text() == "again"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.bin", "c.parquet", "d.csv"]


@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_every_file_of_a_run_follows_the_umask(tmp_path: Path, small_scenario_text: str, umask: None, mask: int) -> None:
    scen = tmp_path / "small.toml"
    scen.write_text(small_scenario_text, encoding="utf-8")
    out = tmp_path / "out"
    os.umask(mask)
    result = runner.invoke(app, ["run", str(scen), "-o", str(out), "-q"])
    os.umask(0o022)
    assert result.exit_code == 0, result.output
    files = [p for p in out.rglob("*") if p.is_file()]
    assert {"report.html", "metrics.csv", "timeseries.nc", "scenario.toml", "runs.csv"} <= {p.name for p in files}
    assert any(p.suffix == ".png" for p in files)
    for p in files:
        assert _mode(p) == 0o666 & ~mask, (p.name, oct(_mode(p)))


# ------------------------------------------------------------------------------------------------ timeseries.nc
def test_timeseries_keeps_units_long_names_and_cf_attributes(tmp_path: Path, small_scenario_text: str) -> None:
    scen = tmp_path / "small.toml"
    scen.write_text(small_scenario_text, encoding="utf-8")
    out = tmp_path / "out"
    assert runner.invoke(app, ["run", str(scen), "-o", str(out), "-q", "--no-figures", "--no-report"]).exit_code == 0
    with xr.open_dataset(out / "timeseries.nc", engine="scipy") as ds:
        assert ds.attrs["Conventions"] == "CF-1.8"
        assert ds["time"].attrs["units"] == "s" and ds["time"].attrs["standard_name"] == "time"
        assert ds["time"].dtype == np.float64  # "s" is not decoded into timedeltas
        for name, var in ds.data_vars.items():
            assert var.attrs.get("units"), name
            assert var.attrs.get("long_name"), name
        assert ds["eta"].attrs["units"] == "m, m, rad"
        assert ds["tau"].attrs["units"] == "N, N, N m"
        assert ds["formation_error"].attrs["units"] == "m"
        assert list(ds["dof_units"].values) == ["m", "m", "rad"]
        assert list(ds["dof_force_units"].values) == ["N", "N", "N m"]
        assert ds["t_diverged"].attrs["units"] == "s"


# ------------------------------------------------------------------------------------------------ output directories
def test_prepare_output_dir_refuses_results_and_force_clears_only_shoal_files(tmp_path: Path) -> None:
    d = tmp_path / "out"
    assert prepare_output_dir(d, force=False) == []  # created
    (d / "notes.txt").write_text("mine")
    assert prepare_output_dir(d, force=False) == []  # unrelated files are not results
    for name in ("metrics.csv", "report.html", "fleet.gif", ".runs.csv.0123abcd.tmp"):
        (d / name).write_text("old")
    (d / "figures").mkdir()
    (d / "figures" / "errors.png").write_bytes(b"png")
    (d / "figures" / "sketch.svg").write_text("mine")
    with pytest.raises(OutputDirError, match=r"already holds results .*--force"):
        prepare_output_dir(d, force=False)
    assert (d / "metrics.csv").exists()  # refusing removes nothing
    removed = prepare_output_dir(d, force=True)
    assert {p.name for p in removed} == {"metrics.csv", "report.html", "fleet.gif", ".runs.csv.0123abcd.tmp", "errors.png"}
    assert sorted(p.relative_to(d).as_posix() for p in d.rglob("*")) == ["figures", "figures/sketch.svg", "notes.txt"]
    assert shoal_outputs(d) == []


def test_prepare_output_dir_never_clears_a_sweep_store_or_uses_a_file(tmp_path: Path) -> None:
    store = tmp_path / "store"
    store.mkdir()
    (store / "manifest.json").write_text("{}")
    for force in (False, True):
        with pytest.raises(OutputDirError, match="sweep store"):
            prepare_output_dir(store, force=force)
    assert (store / "manifest.json").exists()
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OutputDirError, match="is a file"):
        prepare_output_dir(f, force=True)


@pytest.mark.parametrize(
    "title", ["<script>alert(1)</script>", "../../etc/passwd", 'a b/c\\d:e*?"|', "", "..", "ünïcode näme", "x" * 300]
)
def test_default_output_names_are_safe(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, title: str) -> None:
    monkeypatch.chdir(tmp_path)
    path = default_out(title)
    assert path.parent == Path("runs")
    assert re.fullmatch(r"[A-Za-z0-9._-]+", path.name), path.name
    assert not path.name.startswith(".") and len(path.name) <= 100
    assert safe_name(title) not in ("", ".", "..")


def test_default_output_never_reuses_a_directory(tmp_path: Path) -> None:
    (tmp_path / "r").mkdir()
    (tmp_path / "r-2").mkdir()
    assert unique_dir(tmp_path / "r") == tmp_path / "r-3"
    assert unique_dir(tmp_path / "new") == tmp_path / "new"


# ------------------------------------------------------------------------------------------------ units and names
def test_metric_units_follow_the_dof_and_the_effort_signal() -> None:
    assert [metric_unit("max_error", d) for d in range(3)] == ["m", "m", "rad"]
    assert [metric_unit("recovery_time", d) for d in range(3)] == ["s", "s", "s"]
    assert [metric_unit("max_abs_control_effort", d, "u") for d in range(3)] == ["m/s^2", "m/s^2", "rad/s^2"]
    assert [metric_unit("max_abs_control_effort_after_fault", d, "tau_earth") for d in range(3)] == ["N", "N", "N m"]
    assert metric_label("max_abs_control_effort", "u") == "max |u|"
    assert metric_label("max_abs_control_effort", "tau_body") == "max |tau|"
    assert metric_label("max_abs_control_effort_after_fault", "tau_earth") == "max |tau_eta| after fault"


# ------------------------------------------------------------------------------------------------ tables for scripts
def _table() -> TableData:
    return TableData(
        "t",
        "title [not markup]",
        [Column("name", "name"), Column("v", "value (m)", "m", numeric=True), Column("empty", "empty", numeric=True)],
        [{"name": "thesis/3.7.4.1-literal", "v": 1.25, "empty": ""}, {"name": "[[faults]]", "v": math.nan, "empty": None}],
    )


def test_empty_columns_are_dropped_and_plain_output_is_tab_separated() -> None:
    t = without_empty_columns(_table())
    assert [c.key for c in t.columns] == ["name", "v"]
    lines = to_plain(t).splitlines()
    assert lines[0] == "# title [not markup]"
    assert lines[1:] == ["name\tvalue (m)", "thesis/3.7.4.1-literal\t1.25", "[[faults]]\tnan"]


def test_json_values_are_strict_json() -> None:
    assert json_value({"a": math.nan, "b": [np.float64(2.0), math.inf], "c": np.int64(3)}) == {
        "a": None,
        "b": [2.0, None],
        "c": 3,
    }


@pytest.mark.parametrize("width", [40, 80])
def test_rich_tables_never_cut_names_or_eat_brackets(width: int) -> None:
    import io

    from rich.console import Console

    buf = io.StringIO()
    emit(Console(file=buf, width=width), [_table()], "rich")
    text = buf.getvalue()
    assert "thesis/3.7.4.1-literal" in text and "[[faults]]" in text and "1.25" in text
    assert "empty" not in text
    assert "…" not in text


# ------------------------------------------------------------------------------------------------ tolerance
def test_thesis_delay_limits_agree_with_the_table_data() -> None:
    from shoal.reproduce.compare import load_thesis_tables

    rows = [v for v in load_thesis_tables() if v.table == "4.18"]
    assert len(rows) == len(THESIS_DELAY_LIMITS) == 4
    for v in rows:
        sev = float(re.search(r"severity (0\.\d+)", v.note).group(1))  # type: ignore[union-attr]
        published = THESIS_DELAY_LIMITS[sev].value
        assert (math.isinf(published) and math.isinf(v.value)) or published == v.value
    assert THESIS_SEVERITY_LIMITS["over"].value == 0.5 and THESIS_SEVERITY_LIMITS["under"].value == 0.7
    assert THESIS_ISOLATION_LIMIT.value == 0.5


def _boundary(b: float, recovered: bool = True, sev: float = 0.95) -> Boundary:
    return Boundary(
        "detection_delay", "max detection delay (s)", f"severity {sev:.0%}", "dt=0.05", b, recovered, (0.0, 20.0), 25, "", "s",
        THESIS_DELAY_LIMITS.get(sev),
    )  # fmt: skip


def test_boundary_results_spell_out_no_limit_found() -> None:
    assert (_boundary(2.75).result, _boundary(2.75).text()) == ("limit", "2.75 s")
    assert _boundary(20.0).result == "no limit found"
    assert _boundary(20.0).text() == "no limit found (up to 20 s searched)"
    assert _boundary(0.0, recovered=False).result == "not recovered"
    assert THESIS_DELAY_LIMITS[0.8].text() == "no limit (Table 4.18)"
    md = boundaries_markdown([_boundary(20.0, sev=0.8), _boundary(2.75)], RecoveryCriterion())
    assert "| no limit found (up to 20 s searched) | no limit (Table 4.18) |" in md
    assert "| 2.75 s | 1 s (Table 4.18) |" in md


def test_a_network_tolerance_says_fails_and_survives_where_a_fault_tolerance_says_recovered() -> None:
    import dataclasses

    from shoal.study.tolerance import _search

    failed = _boundary(0.0, recovered=False)
    assert failed.text() == "not recovered even at 0 s"
    assert dataclasses.replace(failed, wording="survival").text() == "fails even at 0 s"
    ok = {0.0: False, 0.5: True, 1.0: False}
    assert _search(ok.__getitem__, 0.0, 1.0, 3, 0.1, again="survives") == (0.0, False, 3, "survives again at 0.5")
    assert _search(ok.__getitem__, 0.0, 1.0, 3, 0.1)[3] == "recovers again at 0.5"


def test_tolerance_command_table_csv_and_json(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import json

    import shoal.study.tolerance as tol

    rows = [_boundary(2.75), _boundary(20.0, sev=0.8)]
    monkeypatch.setattr(tol, "analyse", lambda *a, **k: rows)
    out = tmp_path / "tol"
    args = ["tolerance", "thesis/4.3.3.2", "--vary", "detection_delay", "-o", str(out)]
    result = runner.invoke(app, args, env={"COLUMNS": "120"})
    assert result.exit_code == 0, result.output
    assert "no limit found (up to 20 s searched)" in result.output
    assert "1 s (Table 4.18)" in result.output and "no limit (Table 4.18)" in result.output
    with (out / "tolerance.csv").open(newline="") as fh:
        recs = list(csv.DictReader(fh))
    assert [r["result"] for r in recs] == ["limit", "no limit found"]
    assert [r["unit"] for r in recs] == ["s", "s"]
    assert [r["thesis_limit"] for r in recs] == ["1.0", "inf"]
    assert (out / "tolerance.png").read_bytes()[:4] == b"\x89PNG"
    again = runner.invoke(app, args)
    assert again.exit_code == 2 and "--force" in again.output
    res = runner.invoke(app, [*args, "--force", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    assert [r["result"] for r in data["tables"]["tolerance"]["rows"]] == ["limit", "no limit found"]
    assert data["tables"]["tolerance"]["rows"][1]["thesis_limit"] is None  # inf is not JSON


def test_unwritable_output_directories_are_named(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, small_scenario_text: str
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputDirError, match=r"cannot write the output directory .*file/sub"):
        prepare_output_dir(blocker / "sub", force=False)
    scen = tmp_path / "small.toml"
    scen.write_text(small_scenario_text, encoding="utf-8")
    res = runner.invoke(app, ["run", str(scen), "-o", str(blocker / "sub"), "-q"], env={"COLUMNS": "300"})
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert res.output.strip().startswith("error:") and len(res.output.strip().splitlines()) == 1
    monkeypatch.setattr(os, "access", lambda *a, **k: False)  # as root, permissions cannot be taken away
    with pytest.raises(OutputDirError, match="cannot write the output directory"):
        prepare_output_dir(tmp_path / "ro", force=False)

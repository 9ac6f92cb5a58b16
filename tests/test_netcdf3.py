"""timeseries.nc without xarray: the file xarray would write for the same runs, read back without xarray or pandas."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from scipy.io import netcdf_file

from shoal.io import netcdf3
from shoal.io.outcome import RunOutcome
from shoal.io.outputs import timeseries_dataset, write_timeseries
from shoal.report.data import MetricRow, pivot_first, read_metrics, read_timeseries
from shoal.sim.result import Result


def _result(t_size: int, n: int, seed: int, status: str = "ok") -> Result:
    rng = np.random.default_rng(seed)
    t = np.arange(t_size) * 0.5

    def arr() -> np.ndarray:
        return rng.normal(size=(t_size, n, 3))

    return Result(
        scheme=f"scheme{seed}",
        t=t,
        eta=arr(),
        nu=arr(),
        tau=arr(),
        tau_applied=arr(),
        z1d=arr(),
        z1d_dot=arr(),
        u=arr(),
        leader=rng.normal(size=(t_size, 3)),
        sigma=rng.normal(size=(n, 3)),
        status=status,  # type: ignore[arg-type]
        t_diverged=None if status == "ok" else float(t[-1]),
        metadata={"scenario": "test/nc"},
    )


def _outcomes() -> list[RunOutcome]:
    """Two cases of 3 and 5 agents; a diverged run that stops early; the formation error in some runs only."""
    a = _result(9, 3, 1)
    b = _result(4, 3, 2, status="diverged")
    c = _result(9, 5, 3)
    return [
        RunOutcome("a", a.scheme, "A", a, formation_error=np.abs(a.eta[:, :, 0])),
        RunOutcome("a", b.scheme, "B", b, formation_error=np.abs(b.eta[:, :, 0])),
        RunOutcome("bb", c.scheme, "C with a longer label", c),
    ]


def _xarray_reference(outcomes: list[RunOutcome]) -> Any:
    """The layout as shoal built it with xarray before timeseries.nc was written without it (same attributes)."""
    from shoal.io.outputs import _DOF_UNITS, _source

    datasets, attrs = [], {}
    for o in outcomes:
        ds = o.result.to_xarray()
        ds.attrs = {}
        if o.formation_error is not None:
            ds["formation_error"] = (
                ("time", "agent"),
                o.formation_error,
                {"long_name": "mean | |p_i - p_j| - |sigma_i - sigma_j| | over the scenario-graph neighbours", "units": "m"},
            )
        for name, var in ds.variables.items():
            attrs.setdefault(str(name), dict(var.attrs))
        datasets.append(ds)
    combined = xr.concat(
        datasets, dim="run", join="outer", fill_value=np.nan, combine_attrs="drop", coords="minimal", compat="override"
    )
    combined = combined.assign_coords(
        run=("run", np.arange(len(outcomes)), {"long_name": "run index (one per case and scheme)"}),
        case=("run", [o.case for o in outcomes], {"long_name": "scenario case label"}),
        scheme=("run", [o.scheme for o in outcomes], {"long_name": "control scheme id"}),
        status=("run", [o.result.status for o in outcomes], {"long_name": "run status (ok, diverged, failed)"}),
        t_diverged=(
            "run",
            [np.nan if o.result.t_diverged is None else o.result.t_diverged for o in outcomes],
            {"long_name": "time the run diverged (NaN: it did not)", "units": "s"},
        ),
    )
    for name, a in attrs.items():
        if name in combined.variables:
            combined[name].attrs = {**a, **combined[name].attrs}
    combined["time"].attrs.update({"standard_name": "time", "long_name": "simulation time", "axis": "T"})
    combined["agent"].attrs.update({"long_name": "agent id (1-based)"})
    for dim, (coord, units) in _DOF_UNITS.items():
        combined[dim].attrs.update({"long_name": f"degree of freedom ({', '.join(units)})"})
        combined = combined.assign_coords({coord: (dim, list(units), {"long_name": f"unit of each {dim}"})})
    combined.attrs = {
        "Conventions": "CF-1.8",
        "title": "shoal simulation output",
        "source": _source(),
        "scenario": "test/nc",
        "comment": (
            "variables along dof, dof_body or dof_force mix units per entry (their units attribute lists them, "
            "and the coordinates dof_units, dof_body_units, dof_force_units give one per entry)"
        ),
    }
    return combined


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("nc")
    ours, theirs = tmp / "ours.nc", tmp / "xarray.nc"
    outcomes = _outcomes()
    write_timeseries(ours, outcomes)
    _xarray_reference(outcomes).to_netcdf(theirs, engine="scipy")
    return ours, theirs


def test_the_file_is_the_one_xarray_writes(files: tuple[Path, Path]) -> None:
    ours, theirs = files
    with xr.open_dataset(ours, engine="scipy") as a, xr.open_dataset(theirs, engine="scipy") as b:
        xr.testing.assert_identical(a.load(), b.load())
        assert a["eta"].sizes == {"run": 3, "time": 9, "agent": 5, "dof": 3}
        assert np.isnan(a["eta"].values[1, 4:]).all() and np.isnan(a["eta"].values[0, :, 3:]).all()  # padding
        assert np.isnan(a["formation_error"].values[2]).all()  # absent from that run
    # undecoded: the same types, dimensions, attributes (coordinates, _FillValue, _Encoding) and bytes
    fa, fb = netcdf_file(ours, "r", mmap=False), netcdf_file(theirs, "r", mmap=False)
    assert fa.version_byte == fb.version_byte == 2 and fa.dimensions == fb.dimensions
    assert fa._attributes == fb._attributes and set(fa.variables) == set(fb.variables)
    for name, va in fa.variables.items():
        vb = fb.variables[name]
        assert (va.dimensions, va.typecode()) == (vb.dimensions, vb.typecode()), name
        assert {k: str(v) for k, v in va._attributes.items()} == {k: str(v) for k, v in vb._attributes.items()}, name
        assert va.data.tobytes() == vb.data.tobytes(), name


def test_timeseries_dataset_is_what_xarray_reads() -> None:
    outcomes = _outcomes()
    xr.testing.assert_identical(timeseries_dataset(outcomes), _xarray_reference(outcomes))


def test_reader_gives_the_variables_xarray_decodes(files: tuple[Path, Path]) -> None:
    ours, theirs = files
    for path in (ours, theirs):  # also a file written by xarray's scipy engine
        ts = read_timeseries(path)
        with xr.open_dataset(path, engine="scipy") as ds:
            assert {d: n for d, n in ts.dims.items() if not d.startswith("string")} == dict(ds.sizes)
            assert set(ts.variables) == set(ds.variables)
            for name, v in ts.variables.items():
                assert v.dims == ds[name].dims, name
                expected = ds[name].values
                if expected.dtype.kind in "OUS":
                    assert [str(x) for x in v.data.ravel()] == [str(x) for x in expected.ravel()], name
                else:
                    np.testing.assert_array_equal(v.data, expected, err_msg=name)
            assert ts.attrs == ds.attrs


def test_writer_refuses_what_netcdf3_cannot_hold() -> None:
    with pytest.raises(ValueError, match="does not fit"):
        netcdf3.encode({"big": netcdf3.Variable(("n",), np.array([2**40]))})
    with pytest.raises(TypeError, match="no netCDF-3 type"):  # xarray stores bool as int8 with an attribute: not needed here
        netcdf3.encode({"flag": netcdf3.Variable(("n",), np.array([True]))})
    with pytest.raises(ValueError, match="shape"):
        netcdf3.to_bytes({"n": 3}, netcdf3.encode({"x": netcdf3.Variable(("n",), np.zeros(2))}), {})
    with pytest.raises(ValueError, match="not a netCDF-3"):
        netcdf3.read(Path(__file__))
    empty = netcdf3.encode({"t": netcdf3.Variable(("t",), np.zeros(0))})  # would read as a record dimension
    with pytest.raises(ValueError, match="'t' has size 0"):
        netcdf3.to_bytes({"t": 0}, empty, {})


def test_pivot_first_is_pandas_pivot_table() -> None:
    """Order, skipped NaN, dropped empty keys and duplicates as ``pivot_table(aggfunc="first", sort=False)``."""
    rng = np.random.default_rng(7)
    for _ in range(80):
        rows = [
            MetricRow(
                "",
                str(rng.choice(["s2", "s1", "s3"])),
                str(rng.choice(["2", "1", "10", "team"])),
                str(rng.choice(["psi", "x", "y"])),
                str(rng.choice(["m2", "m1", "m3"])),
                float(rng.choice([np.nan, rng.normal()], p=[0.3, 0.7])),
            )
            for _ in range(int(rng.integers(1, 40)))
        ]
        df = pd.DataFrame([r.__dict__ for r in rows])
        if df["value"].isna().all():
            continue
        for index, columns in ((["scheme", "agent", "dof"], ["metric"]), (["scheme", "agent"], ["metric", "dof"])):
            piv = df.pivot_table(index=index, columns=columns, values="value", aggfunc="first", sort=False)
            keys, cells = pivot_first(rows, index, columns)
            assert keys == list(piv.index)
            assert {col for c in cells.values() for col in c} == {c if isinstance(c, tuple) else (c,) for c in piv.columns}
            for key in keys:
                for col in piv.columns:
                    expected = piv.loc[key, col]
                    got = cells[key].get(col if isinstance(col, tuple) else (col,), np.nan)
                    assert got == expected or (np.isnan(expected) and np.isnan(got))


def test_read_metrics_reads_numbers_and_blanks(tmp_path: Path) -> None:
    path = tmp_path / "metrics.csv"
    path.write_text("case,scheme,agent,dof,metric,value,unit\n,s,1,x,max_error,0.5,m\na,s,team,psi,recovery_time,,s\n")
    rows = read_metrics(path)
    assert rows[0] == MetricRow("", "s", "1", "x", "max_error", 0.5)
    assert rows[1].case == "a" and np.isnan(rows[1].value)
    assert read_metrics(tmp_path / "missing.csv") == ()

"""Writers for the files of a run directory."""

from __future__ import annotations

import csv
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shoal.study.runner import RunOutcome


def _atomic_write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)
    os.replace(tmp, path)


def write_csv(path: Path, rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> None:
    """Write rows with exactly ``columns`` (atomically)."""
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    _atomic_write_text(path, buf.getvalue())


def write_timeseries(path: Path, outcomes: Sequence[RunOutcome]) -> None:
    """All runs in one NetCDF file, stacked along a ``run`` dimension.

    Runs with fewer agents or samples (a diverged run) are padded with NaN;
    ``case``, ``scheme`` and ``status`` are coordinates of ``run``.
    """
    import xarray as xr

    if not outcomes:
        return
    datasets = []
    for o in outcomes:
        ds = o.result.to_xarray()
        ds.attrs = {}
        if o.formation_error is not None:
            ds["formation_error"] = (
                ("time", "agent"),
                o.formation_error,
                {"long_name": "mean | |p_i - p_j| - |sigma_i - sigma_j| | over the scenario-graph neighbours", "units": "m"},
            )
        datasets.append(ds)
    combined = xr.concat(
        datasets, dim="run", join="outer", fill_value=np.nan, combine_attrs="drop", coords="minimal", compat="override"
    )
    combined = combined.assign_coords(
        run=np.arange(len(outcomes)),
        case=("run", [o.case for o in outcomes]),
        scheme=("run", [o.scheme for o in outcomes]),
        status=("run", [o.result.status for o in outcomes]),
        t_diverged=("run", [np.nan if o.result.t_diverged is None else o.result.t_diverged for o in outcomes]),
    )
    first = outcomes[0].result.metadata
    combined.attrs = {
        "title": "shoal simulation output",
        "scenario": str(first.get("scenario", "")),
        "conventions": "CF-1.8 (partial)",
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    combined.to_netcdf(tmp, engine="scipy")
    os.replace(tmp, path)


def write_resolved_scenario(path: Path, raw: dict[str, Any]) -> None:
    """Write the scenario as run (defaults filled in), so the run can be repeated."""
    import tomli_w

    _atomic_write_text(path, tomli_w.dumps(_drop_none(raw)))


def _drop_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj]
    return obj

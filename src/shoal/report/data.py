"""Read a run directory (``shoal run`` output) back into labelled data.

Everything the report and the animation show comes from the files of the run
directory: ``scenario.toml`` (re-validated and expanded into cases, so the
graph, formation, faults and FDI model are rebuilt exactly as they were run),
``runs.csv``, ``metrics.csv`` and ``timeseries.nc``.
"""

from __future__ import annotations

import csv
import math
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ScenarioError
from shoal.io import netcdf3

if TYPE_CHECKING:  # pragma: no cover
    from shoal.scenarios.loader import CaseSpec, LoadedScenario

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class MetricRow:
    """One row of ``metrics.csv`` (``value`` NaN where the file has no number)."""

    case: str
    scheme: str
    agent: str
    dof: str
    metric: str
    value: float


#: a cell of :func:`pivot_first`: (index key, column key) -> value
Pivot = tuple[list[tuple[str, ...]], dict[tuple[str, ...], dict[tuple[str, ...], float]]]


def pivot_first(rows: Iterable[MetricRow], index: Sequence[str], columns: Sequence[str]) -> Pivot:
    """The first number of each (``index``, ``columns``) key of ``rows``: ``(index keys in order, cells)``.

    What ``pandas.DataFrame.pivot_table(aggfunc="first", sort=False)`` gives:
    NaN values are skipped, an index key without any number is left out, and
    the keys are sorted level by level.  A level's values come in the order
    they first appear in ``rows``, or, when some value of the level is left
    with no number at all, in the order they first appear among the rows of
    the (index, column) keys that have one.  ``cells[key][column]`` is missing
    where there is no number.
    """
    rows = list(rows)
    full = [(tuple(getattr(r, k) for k in index), tuple(getattr(r, c) for c in columns)) for r in rows]
    cells: dict[tuple[str, ...], dict[tuple[str, ...], float]] = {}
    for (key, col), r in zip(full, rows, strict=True):
        if not math.isnan(r.value):
            cells.setdefault(key, {}).setdefault(col, r.value)
    kept = [key for key, col in full if col in cells.get(key, {})]
    orders = []
    for level in range(len(index)):
        everywhere = list(dict.fromkeys(key[level] for key, _ in full))
        used = list(dict.fromkeys(key[level] for key in kept))
        orders.append({v: i for i, v in enumerate(everywhere if len(used) == len(everywhere) else used)})
    keys = sorted(cells, key=lambda k: tuple(order[v] for order, v in zip(orders, k, strict=True)))
    return keys, cells


@dataclass(frozen=True)
class RunRecord:
    """One row of ``runs.csv`` plus its index on the ``run`` dimension of ``timeseries.nc``."""

    index: int
    case: str
    scheme: str
    label: str
    status: str
    t_diverged: float | None
    message: str = ""

    @property
    def ok(self) -> bool:
        """True when the run finished without diverging."""
        return self.status == "ok"


@dataclass(frozen=True)
class CaseInfo:
    """What a case of the scenario is, in the objects ``shoal.scenarios.build`` makes."""

    label: str
    description: str
    vehicles: tuple[str, ...]
    edges: tuple[tuple[int, int, float], ...]  #: (j, i, a_ij): i receives from j, 1-based
    pinning: tuple[float, ...]  #: a_i0 per agent
    graph_name: str
    undirected: bool
    offsets: FloatArray  #: (N, 3) formation offsets sigma_i
    reference: tuple[str, str, str]
    faults: tuple[dict[str, Any], ...]
    fdi_reports: tuple[dict[str, Any], ...]  #: what the FDI module tells the controller
    fdi_mode: str
    spec: Any = field(repr=False, default=None)  #: the case's ScenarioSpec

    @property
    def n_agents(self) -> int:
        """Number of agents."""
        return len(self.vehicles)

    def fault_onsets(self) -> dict[int, float]:
        """Earliest fault onset per (1-based) faulty agent."""
        out: dict[int, float] = {}
        for f in self.faults:
            a = int(f["agent"])
            out[a] = min(out.get(a, np.inf), float(f["onset"]))
        return out


@dataclass(frozen=True)
class RunDir:
    """A run directory read back: scenario, per-case information, runs, metrics and time series."""

    path: Path
    scenario: LoadedScenario
    cases: dict[str, CaseInfo]
    runs: tuple[RunRecord, ...]
    metrics: tuple[MetricRow, ...]
    timeseries: netcdf3.Dataset | None

    @property
    def name(self) -> str:
        """Scenario name."""
        return self.scenario.name

    def case_labels(self) -> list[str]:
        """Case labels in file order (``""`` for a scenario without cases)."""
        return list(dict.fromkeys(r.case for r in self.runs)) or list(self.cases)

    def runs_of(self, case: str) -> list[RunRecord]:
        """Runs of one case, in file order."""
        return [r for r in self.runs if r.case == case]

    def series(self, run: RunRecord, var: str) -> FloatArray:
        """Variable ``var`` of one run, NaN padding (a diverged run, fewer agents) trimmed."""
        if self.timeseries is None:
            raise ScenarioError(f"{self.path}: no timeseries.nc; rerun the scenario with `shoal run`")
        v = self.timeseries.variables[var]
        dims = [d for d in v.dims if d != "run"]
        arr = np.asarray(np.take(v.data, run.index, axis=v.dims.index("run")), dtype=float)
        n = self.cases[run.case].n_agents if run.case in self.cases else None
        if arr.ndim >= 2 and "agent" in dims and n is not None:
            arr = np.take(arr, np.arange(n), axis=dims.index("agent"))
        if arr.ndim >= 1 and "time" in dims:
            t_ok = self.valid_time_mask(run)
            arr = arr[t_ok]
        return arr

    def time(self, run: RunRecord) -> FloatArray:
        """Recorded times of one run (s)."""
        assert self.timeseries is not None
        t = np.asarray(self.timeseries.variables["time"].data, dtype=float)
        return t[self.valid_time_mask(run)]

    def valid_time_mask(self, run: RunRecord) -> NDArray[np.bool_]:
        """Samples that the run actually recorded (a diverged run stops early)."""
        assert self.timeseries is not None
        lead = self.timeseries.variables["leader"]
        values = np.asarray(np.take(lead.data, run.index, axis=lead.dims.index("run")), dtype=float)
        return np.asarray(np.isfinite(values).all(axis=1))


def _case_info(case: CaseSpec, source: str) -> CaseInfo:
    from shoal.scenarios.build import build_fdi, build_formation, build_graph

    spec = case.spec
    n = len(spec.fleet.vehicles)
    graph = build_graph(spec.graph, n, source)
    formation = build_formation(spec, n, source)
    fdi = build_fdi(spec, n, source) if spec.faults or spec.fdi.mode == "reports" else None
    reports = tuple(
        {"agent": r.agent, "detected_at": r.detected_at, "severity": tuple(float(s) for s in r.severity)}
        for r in (fdi.reports if fdi is not None else ())
    )
    r = spec.reference
    return CaseInfo(
        label=case.label,
        description=case.description,
        vehicles=tuple(str(v) for v in spec.fleet.vehicles),
        edges=tuple(graph.edges()),
        pinning=tuple(float(x) for x in graph.pinning),
        graph_name=graph.name,
        undirected=graph.is_undirected,
        offsets=np.asarray(formation.offsets, dtype=float),
        reference=(str(r.x), str(r.y), str(r.psi)),
        faults=tuple(f.model_dump(mode="json") for f in spec.faults),
        fdi_reports=reports,
        fdi_mode=spec.fdi.mode,
        spec=spec,
    )


def _float_or_none(s: str) -> float | None:
    try:
        x = float(s)
    except (TypeError, ValueError):
        return None
    return x if np.isfinite(x) else None


def read_metrics(path: Path) -> tuple[MetricRow, ...]:
    """The rows of ``metrics.csv`` (none when the file is missing); a value that is no number is NaN."""
    if not path.is_file():
        return ()
    with path.open(encoding="utf-8", newline="") as fh:
        return tuple(
            MetricRow(r["case"], r["scheme"], r["agent"], r["dof"], r["metric"], _float_or_nan(r.get("value", "")))
            for r in csv.DictReader(fh)
        )


def _float_or_nan(s: str | None) -> float:
    try:
        return float(s)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def read_timeseries(path: Path) -> netcdf3.Dataset:
    """``timeseries.nc`` as its variables (a netCDF-4 file, not written by shoal run, through xarray).

    Raises :class:`ScenarioError` naming the file when neither can read it (cut short, not netCDF).
    """
    try:
        return netcdf3.read(path)
    except ValueError as not_ours:
        import xarray as xr

        try:
            with xr.open_dataset(path) as opened:
                ds = opened.load()
        except Exception:  # truncated or not netCDF at all: a one-line message, not a traceback
            reason = str(not_ours).removeprefix(f"{path}: ")
            raise ScenarioError(
                f"cannot read it ({reason}); rerun the scenario with `shoal run` to write it again", source=str(path)
            ) from None
        variables = {
            str(k): netcdf3.Variable(tuple(map(str, v.dims)), np.asarray(v.values), dict(v.attrs))
            for k, v in ds.variables.items()
        }
        return netcdf3.Dataset({str(k): int(n) for k, n in ds.sizes.items()}, variables, dict(ds.attrs))


def load_run_dir(path: Path | str) -> RunDir:
    """Read a ``shoal run`` output directory.

    Raises :class:`ScenarioError` when the directory is not one (no ``scenario.toml``).
    """
    from shoal.scenarios.loader import load_raw

    root = Path(path)
    scen = root / "scenario.toml"
    if not scen.is_file():
        raise ScenarioError("not a run directory (no scenario.toml); give a directory written by `shoal run`", source=str(root))
    raw = tomllib.loads(scen.read_text(encoding="utf-8"))
    loaded = load_raw(raw, str(scen))
    cases = {c.label: _case_info(c, str(scen)) for c in loaded.cases}
    runs: list[RunRecord] = []
    runs_csv = root / "runs.csv"
    if runs_csv.is_file():
        with runs_csv.open(encoding="utf-8", newline="") as fh:
            for k, row in enumerate(csv.DictReader(fh)):
                runs.append(
                    RunRecord(
                        k,
                        row.get("case", "") or "",
                        row["scheme"],
                        row.get("label", "") or row["scheme"],
                        row.get("status", "ok") or "ok",
                        _float_or_none(row.get("t_diverged_s", row.get("t_diverged", ""))),  # t_diverged before units
                        row.get("message", "") or "",
                    )
                )
    ts = None
    nc = root / "timeseries.nc"
    if nc.is_file():
        ts = read_timeseries(nc)
        n_ts = ts.dims.get("run", 0)
        runs = [r for r in runs if r.index < n_ts]
    return RunDir(root, loaded, cases, tuple(runs), read_metrics(root / "metrics.csv"), ts)


def outcomes_from_run_dir(run_dir: RunDir | Path | str) -> list[Any]:
    """The runs of a run directory as :class:`~shoal.io.outcome.RunOutcome` (results rebuilt from
    ``timeseries.nc``; metrics left empty), e.g. to draw the thesis figures without simulating again."""
    from shoal.io.outcome import RunOutcome
    from shoal.sim.result import Result

    rd = run_dir if isinstance(run_dir, RunDir) else load_run_dir(run_dir)
    if rd.timeseries is None:
        return []
    out = []
    for r in rd.runs:
        info = rd.cases.get(r.case)
        meta: dict[str, Any] = {"scenario": rd.name, "case": r.case, "scheme": r.scheme}
        if info is not None and info.faults:
            meta["t_fault"] = min(float(f["onset"]) for f in info.faults)
        status = r.status if r.status in ("ok", "diverged", "failed") else "failed"
        res = Result(
            scheme=r.scheme,
            t=rd.time(r),
            eta=rd.series(r, "eta"),
            nu=rd.series(r, "nu"),
            tau=rd.series(r, "tau"),
            tau_applied=rd.series(r, "tau_applied"),
            z1d=rd.series(r, "z1d"),
            z1d_dot=rd.series(r, "z1d_dot"),
            u=rd.series(r, "u"),
            leader=rd.series(r, "leader"),
            sigma=rd.series(r, "sigma"),
            status=status,  # type: ignore[arg-type]
            t_diverged=r.t_diverged,
            message=r.message,
            metadata=meta,
        )
        out.append(RunOutcome(r.case, r.scheme, r.label, res))
    return out

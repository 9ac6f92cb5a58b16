"""Read a run directory (``shoal run`` output) back into labelled data.

Everything the report and the animation show comes from the files of the run
directory: ``scenario.toml`` (re-validated and expanded into cases, so the
graph, formation, faults and FDI model are rebuilt exactly as they were run),
``runs.csv``, ``metrics.csv`` and ``timeseries.nc``.
"""

from __future__ import annotations

import csv
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ScenarioError

if TYPE_CHECKING:  # pragma: no cover
    import pandas as pd
    import xarray as xr

    from shoal.scenarios.loader import CaseSpec, LoadedScenario

FloatArray = NDArray[np.float64]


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
    metrics: pd.DataFrame
    timeseries: xr.Dataset | None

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
        arr = np.asarray(self.timeseries[var].isel(run=run.index).values, dtype=float)
        n = self.cases[run.case].n_agents if run.case in self.cases else None
        if arr.ndim >= 2 and "agent" in self.timeseries[var].dims and n is not None:
            ax = list(self.timeseries[var].dims).index("agent") - 1
            arr = np.take(arr, np.arange(n), axis=ax)
        if arr.ndim >= 1 and "time" in self.timeseries[var].dims:
            t_ok = self.valid_time_mask(run)
            arr = arr[t_ok]
        return arr

    def time(self, run: RunRecord) -> FloatArray:
        """Recorded times of one run (s)."""
        assert self.timeseries is not None
        t = np.asarray(self.timeseries["time"].values, dtype=float)
        return t[self.valid_time_mask(run)]

    def valid_time_mask(self, run: RunRecord) -> NDArray[np.bool_]:
        """Samples that the run actually recorded (a diverged run stops early)."""
        assert self.timeseries is not None
        lead = np.asarray(self.timeseries["leader"].isel(run=run.index).values, dtype=float)
        return np.asarray(np.isfinite(lead).all(axis=1))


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


def read_metrics(path: Path) -> pd.DataFrame:
    """``metrics.csv`` as a DataFrame (case and agent kept as strings)."""
    import pandas as pd

    cols = ["case", "scheme", "agent", "dof", "metric", "value"]
    if not path.is_file():
        return pd.DataFrame(columns=cols)
    df = pd.read_csv(path, dtype={"case": str, "scheme": str, "agent": str, "dof": str, "metric": str}, keep_default_na=False)
    df["value"] = pd.to_numeric(df["value"], errors="coerce")
    return df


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
        import xarray as xr

        with xr.open_dataset(nc, engine="scipy") as opened:
            ts = opened.load()
        n_ts = ts.sizes.get("run", 0)
        runs = [r for r in runs if r.index < n_ts]
    return RunDir(root, loaded, cases, tuple(runs), read_metrics(root / "metrics.csv"), ts)


def outcomes_from_run_dir(run_dir: RunDir | Path | str) -> list[Any]:
    """The runs of a run directory as :class:`~shoal.study.runner.RunOutcome` (results rebuilt from
    ``timeseries.nc``; metrics left empty), e.g. to draw the thesis figures without simulating again."""
    from shoal.sim.result import Result
    from shoal.study.runner import RunOutcome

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

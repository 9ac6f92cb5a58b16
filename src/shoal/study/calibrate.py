"""Calibrate the constants a paper leaves unstated against its published numbers.

:func:`calibrate` fits named scenario parameters -- any dotted key of a
scenario table (``controller.consensus_smoothing``), for one scheme only with
``schemes.ID.<key>`` (``schemes.centralized.controller.consensus_smoothing``),
continuous within bounds or discrete among choices -- so that the metrics of
shoal's runs match a set of published values.  The fit minimises the robust
(soft-L1) sum of squared *log relative errors* ``log(shoal / published)``
with :func:`scipy.optimize.least_squares` (bounded trust region) after a
batched scan of starting points; discrete choices are enumerated.  Every
evaluation runs many parameter points and scenarios in one call of the batched
engine (:func:`shoal.sim.batch.simulate_batch`), and every evaluated point is
cached on disk keyed by scenario content and parameter values, so a rerun
continues where the last one stopped.

The fitted values are written as a scenario *overlay* (TOML, see
:func:`overlay_from_values`) that any scenario can ``include``; the
evaluation applies exactly that overlay (``shoal.scenarios.loader.apply_overlay``),
so what was fitted is what an including scenario runs.

The published values and the rule that says whether a number "matches" are
passed in (``targets``, ``compare``), so the module serves any paper whose
tables are transcribed in the ``thesis_tables.csv`` layout; the command line
wires in :mod:`shoal.reproduce.compare`.  Cross-validation
(:func:`cv_folds`) holds out one scenario at a time or k groups of tables,
refits on the rest and scores the held-out numbers.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ShoalError
from shoal.metrics.definitions import compute_metrics
from shoal.scenarios.build import BuiltRun
from shoal.scenarios.loader import apply_overlay, load_raw, set_dotted
from shoal.sim.batch import simulate_batch
from shoal.sim.result import Result
from shoal.study.runner import RunOutcome, all_runs
from shoal.study.sweep import check_key, parse_value, scenario_hash

FloatArray = NDArray[np.float64]

#: Cache format (bump when the stored content changes).
CACHE_VERSION = 1
#: Residual given to a published number shoal cannot produce (a diverged run): log(10).
PENALTY = math.log(10.0)
#: Relative step of the forward differences, in the unit-scaled parameter space.
DIFF_STEP = 0.02


class CalibrationError(ShoalError, ValueError):
    """A calibration request is invalid (bad parameter, no targets, a case sets the key)."""


class Target(Protocol):
    """One published number (``shoal.reproduce.compare.ThesisValue`` fits)."""

    @property
    def table(self) -> str: ...
    @property
    def scenario(self) -> str: ...
    @property
    def case(self) -> str: ...
    @property
    def scheme(self) -> str: ...
    @property
    def metric(self) -> str: ...
    @property
    def value(self) -> float: ...


class Row(Protocol):
    """One comparison (``shoal.reproduce.compare.ComparisonRow`` fits)."""

    @property
    def table(self) -> str: ...
    @property
    def thesis(self) -> float: ...
    @property
    def shoal(self) -> float: ...
    @property
    def rel_diff(self) -> float: ...
    @property
    def status(self) -> str: ...


#: compare(targets of one scenario, its outcomes) -> one row per target, in order.
Compare = Callable[[Sequence[Any], Sequence[RunOutcome]], Sequence[Any]]
#: progress(evaluated points so far, simulated runs so far, message)
Progress = Callable[[int, int, str], None]


# --------------------------------------------------------------------------------------------------------------
# parameters and overlays
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Parameter:
    """One fitted parameter: a dotted scenario key, continuous in [low, high] or one of ``choices``."""

    key: str
    low: float | None = None
    high: float | None = None
    choices: tuple[Any, ...] = ()
    log: bool = False

    @property
    def discrete(self) -> bool:
        """True for a parameter chosen among ``choices``."""
        return bool(self.choices)

    @property
    def scheme(self) -> str | None:
        """The scheme id of a per-scheme key (``schemes.ID.…``), else None."""
        parts = self.key.split(".")
        return parts[1] if parts[0] == "schemes" else None

    def to_unit(self, x: float) -> float:
        """Map a value to [0, 1] (log-spaced for ``log``)."""
        assert self.low is not None and self.high is not None
        if self.log:
            return (math.log(x) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        return (x - self.low) / (self.high - self.low)

    def from_unit(self, u: float) -> float:
        """Inverse of :meth:`to_unit`."""
        assert self.low is not None and self.high is not None
        u = min(max(u, 0.0), 1.0)
        if self.log:
            return math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        return self.low + u * (self.high - self.low)


def parse_parameter(text: str) -> Parameter:
    """Parse ``KEY=LOW:HIGH`` (``:log`` for log spacing) or ``KEY=V1,V2,...`` (discrete).

    ``KEY`` is a dotted scenario key; ``schemes.ID.KEY`` sets it for the
    scheme with that id only.  Values are TOML scalars (bare words are strings).
    """
    key, sep, rest = text.partition("=")
    key, rest = key.strip(), rest.strip()
    if not sep or not key or not rest:
        raise CalibrationError(
            f"--param {text!r}: expected KEY=LOW:HIGH or KEY=V1,V2,... "
            "(e.g. controller.consensus_smoothing=0.2:2 or uncertainty.frame=body_force,earth_acceleration)"
        )
    if "[" in key:
        raise CalibrationError(f"--param {key!r}: list indices cannot be calibrated; give a key of a table")
    parts = key.split(".")
    if parts[0] == "schemes":
        if len(parts) < 4:
            raise CalibrationError(
                f"--param {key!r}: a per-scheme key is schemes.ID.TABLE.KEY, "
                "e.g. schemes.centralized.controller.consensus_smoothing"
            )
        check_key(".".join(parts[2:]), "--param")
    else:
        check_key(key, "--param")
    if ":" in rest and "," not in rest:
        bits = rest.split(":")
        log = bits[-1].strip() == "log"
        nums = bits[:-1] if log else bits
        try:
            low, high = (float(b) for b in nums)
        except ValueError:
            raise CalibrationError(f"--param {key}: {rest!r} is not LOW:HIGH (two numbers, optionally :log)") from None
        if not low < high:
            raise CalibrationError(f"--param {key}: the lower bound must be below the upper bound, got {rest!r}")
        if log and low <= 0:
            raise CalibrationError(f"--param {key}: log spacing needs a positive lower bound, got {low:g}")
        return Parameter(key, low, high, log=log)
    values = tuple(parse_value(t.strip(), key) for t in rest.split(","))
    if len(values) < 2 or len({json.dumps(v) for v in values}) != len(values):
        raise CalibrationError(f"--param {key}: list at least two distinct choices, e.g. {key}=a,b")
    return Parameter(key, choices=values)


def overlay_from_values(values: dict[str, Any]) -> dict[str, Any]:
    """The overlay mapping that sets every ``key = value`` (per-scheme keys under ``[schemes.ID]``)."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        set_dotted(out, key, value, source="<overlay>", where=key)
    return out


#: Scheme override tables a base key of the same table also replaces (as ``shoal sweep`` does).
SCHEME_TABLES = ("controller", "ftc")


def expand_values(values: dict[str, Any], raws: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """``values`` plus ``schemes.ID.KEY`` for every scheme of ``raws`` that overrides a base ``KEY`` itself.

    A base value then takes effect in every scheme, as a sweep's does; an
    explicit per-scheme value wins.
    """
    out = dict(values)
    for key, value in values.items():
        parts = key.split(".")
        if parts[0] not in SCHEME_TABLES or len(parts) < 2:
            continue
        for raw in raws:
            for entry in raw.get("schemes") or []:
                node: Any = entry.get(parts[0]) if isinstance(entry, dict) else None
                for p in parts[1:]:
                    node = node.get(p) if isinstance(node, dict) and p in node else None
                if node is not None:
                    out.setdefault(f"schemes.{entry['id']}.{key}", value)
    return out


def overlay_toml(values: dict[str, Any], description: str = "") -> str:
    """The overlay as TOML text, for ``include = ["this.toml"]``."""
    import tomli_w

    data: dict[str, Any] = {"overlay": {"description": description}} if description else {}
    data.update(overlay_from_values(_plain(values)))
    return tomli_w.dumps(data)


def _plain(values: dict[str, Any]) -> dict[str, Any]:
    return {k: (float(v) if isinstance(v, np.floating) else v) for k, v in values.items()}


# --------------------------------------------------------------------------------------------------------------
# evaluation on the batched engine, with an on-disk cache
# --------------------------------------------------------------------------------------------------------------
@dataclass
class ScenarioSource:
    """One scenario as parsed (includes merged) and where it came from."""

    name: str
    raw: dict[str, Any]
    origin: str


def _stub_result(scheme: str, status: str) -> Result:
    e = np.zeros((0, 0, 3))
    return Result(scheme, np.zeros(0), e, e, e, e, e, e, e, np.zeros((0, 3)), np.zeros((0, 3)), status)  # type: ignore[arg-type]


def _light(run: BuiltRun, status: str, metrics: dict[str, FloatArray]) -> RunOutcome:
    return RunOutcome(run.case, run.scheme, run.label, _stub_result(run.scheme, status), metrics)


@dataclass
class Evaluator:
    """Runs scenarios at parameter points (batched) and scores them against targets."""

    scenarios: dict[str, ScenarioSource]
    compare: Compare
    cache_dir: Path | None = None
    n_threads: int | None = None
    progress: Progress | None = None
    points: int = 0
    runs: int = 0
    hits: int = 0
    _memo: dict[str, list[RunOutcome]] = field(default_factory=dict)

    def _key(self, name: str, values: dict[str, Any]) -> str:
        blob = {"v": CACHE_VERSION, "scenario": scenario_hash(self.scenarios[name].raw), "values": _plain(values)}
        return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()[:32]

    def _read_cache(self, key: str, runs: Sequence[BuiltRun]) -> list[RunOutcome] | None:
        if self.cache_dir is None:
            return None
        path = self.cache_dir / f"{key}.json"
        if not path.is_file():
            return None
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            by = {(d["case"], d["scheme"]): d for d in data["runs"]}
            out = []
            for r in runs:
                d = by[(r.case, r.scheme)]
                out.append(_light(r, d["status"], {m: np.asarray(v, dtype=float) for m, v in d["metrics"].items()}))
            return out
        except (KeyError, ValueError, TypeError):
            return None  # a damaged or foreign file: simulate again

    def _write_cache(self, key: str, outs: Sequence[RunOutcome]) -> None:
        if self.cache_dir is None:
            return
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        data = {
            "runs": [
                {
                    "case": o.case,
                    "scheme": o.scheme,
                    "status": o.result.status,
                    "metrics": {m: np.where(np.isfinite(v), v, np.nan).tolist() for m, v in o.metrics.items()},
                }
                for o in outs
            ]
        }
        tmp = self.cache_dir / f"{key}.json.tmp"
        tmp.write_text(json.dumps(data, allow_nan=True), encoding="utf-8")
        tmp.replace(self.cache_dir / f"{key}.json")

    def outcomes(self, points: Sequence[dict[str, Any]], names: Sequence[str]) -> list[dict[str, list[RunOutcome]]]:
        """The outcomes of every scenario in ``names`` at every point, simulated in as few batched calls as possible."""
        out: list[dict[str, list[RunOutcome]]] = [{} for _ in points]
        pending: list[tuple[int, str, str, list[BuiltRun]]] = []
        for p, values in enumerate(points):
            for name in names:
                overlay = overlay_from_values(expand_values(values, [self.scenarios[name].raw]))
                key = self._key(name, values)
                if key in self._memo:
                    out[p][name] = self._memo[key]
                    continue
                src = self.scenarios[name]
                runs = all_runs(load_raw(apply_overlay(src.raw, overlay), src.origin))
                cached = self._read_cache(key, runs)
                if cached is not None:
                    self.hits += 1
                    self._memo[key] = out[p][name] = cached
                else:
                    pending.append((p, name, key, runs))
        groups: dict[tuple[str, int, float], list[BuiltRun]] = {}
        for _, _, _, runs in pending:
            for r in runs:
                groups.setdefault((repr(r.integrator), r.record_every, r.divergence_threshold), []).append(r)
        results: dict[int, Result] = {}
        for group in groups.values():
            g0 = group[0]
            problems = [r.problem for r in group]
            res = simulate_batch(problems, g0.integrator, g0.record_every, g0.divergence_threshold, self.n_threads)
            results.update({id(r): x for r, x in zip(group, res, strict=True)})
        for p, name, key, runs in pending:
            outs = []
            for r in runs:
                one = results[id(r)]
                metrics = compute_metrics(one, r.metrics) if one.status == "ok" else {}
                outs.append(_light(r, one.status, metrics))
            self._write_cache(key, outs)
            self._memo[key] = out[p][name] = outs
            self.runs += len(runs)
        self.points += len(points)
        if self.progress is not None:
            self.progress(self.points, self.runs, f"{len(points)} point(s), {len(pending)} scenario run set(s) simulated")
        return out

    def rows(self, points: Sequence[dict[str, Any]], targets: Sequence[Any]) -> list[list[Any]]:
        """Per point, one comparison row per target (in target order)."""
        names = sorted({t.scenario for t in targets})
        outs = self.outcomes(points, names)
        by_scn: dict[str, list[int]] = {}
        for k, t in enumerate(targets):
            by_scn.setdefault(t.scenario, []).append(k)
        all_rows: list[list[Any]] = []
        for o in outs:
            rows: list[Any] = [None] * len(targets)
            for name, idx in by_scn.items():
                for k, row in zip(idx, self.compare([targets[k] for k in idx], o[name]), strict=True):
                    rows[k] = row
            all_rows.append(rows)
        return all_rows


def residual(row: Row) -> float | None:
    """The log relative error of one comparison; None when the number cannot be compared at all."""
    if not math.isfinite(row.thesis):
        return None
    if not math.isfinite(row.shoal):
        return PENALTY
    if row.status == "match" and row.rel_diff == 0.0:
        return 0.0  # both below the metric's floor
    if row.thesis == 0.0 or row.shoal == 0.0:
        return float(np.clip(row.rel_diff, -PENALTY, PENALTY))
    return float(np.clip(math.log(abs(row.shoal) / abs(row.thesis)), -PENALTY, PENALTY))


def residuals(rows: Sequence[Row]) -> FloatArray:
    """Residuals of every comparable row."""
    r = [residual(x) for x in rows]
    return np.array([v for v in r if v is not None], dtype=float)


def robust_cost(res: FloatArray, f_scale: float) -> float:
    """The soft-L1 cost least_squares minimises, 2 f^2 (sqrt(1 + (r/f)^2) - 1), averaged over the numbers."""
    if res.size == 0:
        return 0.0
    z = (res / f_scale) ** 2
    return float(np.sum(2.0 * f_scale**2 * (np.sqrt(1.0 + z) - 1.0)) / res.size)


# --------------------------------------------------------------------------------------------------------------
# the fit
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Fit:
    """The best point found for one set of targets."""

    values: dict[str, Any]
    cost: float
    evaluations: int
    candidates: tuple[tuple[dict[str, Any], float], ...] = ()  # (discrete choice, best cost) per combination


def _scan_points(n: int, seed: int = 0) -> FloatArray:
    """Starting points in the unit cube: the centre, a 3-level grid (n <= 2) or a Latin hypercube."""
    if n == 0:
        return np.zeros((1, 0))
    if n <= 2:
        g = np.array(list(itertools.product((0.15, 0.5, 0.85), repeat=n)))
        return g
    from scipy.stats import qmc

    pts = qmc.LatinHypercube(d=n, seed=seed).random(max(8, 4 * n))
    return np.vstack([np.full((1, n), 0.5), pts])


def fit(
    evaluator: Evaluator,
    params: Sequence[Parameter],
    targets: Sequence[Any],
    *,
    fixed: dict[str, Any] | None = None,
    f_scale: float = 0.05,
    max_iterations: int = 25,
) -> Fit:
    """Fit ``params`` to ``targets``: each combination of discrete choices, then least squares on the continuous ones.

    ``f_scale`` is the soft-L1 scale of the log errors (0.05: numbers more than
    ~5 % off count linearly, so a few misprinted table cells do not dominate).
    """
    if not targets:
        raise CalibrationError("no published numbers selected; check --tables / --metrics")
    fixed = dict(fixed or {})
    cont = [p for p in params if not p.discrete]
    disc = [p for p in params if p.discrete]
    combos = [dict(zip([p.key for p in disc], c, strict=True)) for c in itertools.product(*(p.choices for p in disc))]
    n0 = evaluator.points

    def values_at(u: FloatArray, combo: dict[str, Any]) -> dict[str, Any]:
        return {**fixed, **combo, **{p.key: p.from_unit(float(x)) for p, x in zip(cont, u, strict=True)}}

    def res_many(us: Sequence[FloatArray], combo: dict[str, Any]) -> list[FloatArray]:
        rows = evaluator.rows([values_at(u, combo) for u in us], targets)
        return [_fixed_length(residuals(r), len(targets)) for r in rows]

    # one batched scan over every combination and starting point
    starts = _scan_points(len(cont))
    pairs = [(combo, u) for combo in combos for u in starts]
    scan = evaluator.rows([values_at(u, c) for c, u in pairs], targets)
    scan_cost = [robust_cost(_fixed_length(residuals(r), len(targets)), f_scale) for r in scan]
    best: tuple[float, dict[str, Any]] | None = None
    per_combo: list[tuple[dict[str, Any], float]] = []
    for combo in combos:
        ks = [k for k, (c, _) in enumerate(pairs) if c is combo]
        k0 = min(ks, key=lambda k: scan_cost[k])
        u0, c0 = pairs[k0][1], scan_cost[k0]
        u_best = u0
        if cont:
            u_best, c0 = _least_squares(u0, c0, combo, res_many, f_scale, max_iterations)
        per_combo.append((combo, c0))
        if best is None or c0 < best[0]:
            best = (c0, values_at(u_best, combo))
    assert best is not None
    return Fit(best[1], best[0], evaluator.points - n0, tuple(per_combo))


def _fixed_length(r: FloatArray, n: int) -> FloatArray:
    """least_squares needs a residual vector of one length: pad the incomparable numbers with zeros."""
    out = np.zeros(n)
    out[: r.size] = r
    return out


def _least_squares(
    u0: FloatArray,
    c0: float,
    combo: dict[str, Any],
    res_many: Callable[[Sequence[FloatArray], dict[str, Any]], list[FloatArray]],
    f_scale: float,
    max_iterations: int,
) -> tuple[FloatArray, float]:
    from scipy.optimize import least_squares

    n = u0.size
    memo: dict[bytes, FloatArray] = {}

    def fun(u: FloatArray) -> FloatArray:
        k = np.round(u, 12).tobytes()
        if k not in memo:
            memo[k] = res_many([u], combo)[0]
        return memo[k]

    def jac(u: FloatArray) -> FloatArray:
        # forward differences, every perturbed point in one batched evaluation
        steps = [DIFF_STEP if u[i] + DIFF_STEP <= 1.0 else -DIFF_STEP for i in range(n)]
        pts = [u + steps[i] * np.eye(n)[i] for i in range(n)]
        f0 = fun(u)
        fs = res_many(pts, combo)
        return np.column_stack([(fs[i] - f0) / steps[i] for i in range(n)])

    sol = least_squares(
        fun,
        np.clip(u0, 1e-9, 1 - 1e-9),
        jac=jac,
        bounds=(np.zeros(n), np.ones(n)),
        loss="soft_l1",
        f_scale=f_scale,
        max_nfev=max_iterations,
        xtol=1e-3,
        ftol=1e-4,
    )
    c_sol = robust_cost(fun(sol.x), f_scale)
    if c_sol <= c0:
        return np.asarray(sol.x), c_sol
    return u0, c0


# --------------------------------------------------------------------------------------------------------------
# cross-validation and scores
# --------------------------------------------------------------------------------------------------------------
CVMode = Literal["scenario", "tables", "none"]


def _table_key(t: str) -> list[int]:
    return [int(x) if x.isdigit() else 0 for x in t.split(".")]


def cv_folds(targets: Sequence[Any], mode: CVMode, k: int = 3) -> list[tuple[list[int], list[int]]]:
    """(training indices, held-out indices) per fold.

    ``scenario``: leave one scenario out (one fold per scenario of the
    targets); ``tables``: k folds over the sorted table numbers, table j in
    fold j mod k; ``none``: no folds.
    """
    if mode == "none":
        return []
    if mode == "scenario":
        groups = sorted({t.scenario for t in targets})
        assign = {g: j for j, g in enumerate(groups)}
        fold_of = [assign[t.scenario] for t in targets]
        n = len(groups)
    elif mode == "tables":
        tables = sorted({t.table for t in targets}, key=_table_key)
        if k < 2 or k > len(tables):
            raise CalibrationError(f"--folds {k}: k-fold over tables needs 2 <= k <= {len(tables)} (the number of tables)")
        assign = {tb: j % k for j, tb in enumerate(tables)}
        fold_of = [assign[t.table] for t in targets]
        n = k
    else:
        raise CalibrationError(f"unknown cross-validation {mode!r}; use scenario, tables or none")
    if n < 2:
        raise CalibrationError("cross-validation needs at least two scenarios (or use --cv tables, or --cv none)")
    return [([i for i, f in enumerate(fold_of) if f != j], [i for i, f in enumerate(fold_of) if f == j]) for j in range(n)]


@dataclass(frozen=True)
class TableScore:
    """Match rate and median |relative error| of one table, in and out of sample."""

    table: str
    numbers: int
    in_match: float
    in_median: float
    out_match: float = math.nan
    out_median: float = math.nan


def score(rows: Sequence[Row]) -> tuple[float, float, int]:
    """(match rate among comparable numbers, median |rel diff|, comparable count)."""
    comp = [r for r in rows if r.status != "not_comparable" or (math.isfinite(r.thesis) and not math.isfinite(r.shoal))]
    rels = [abs(r.rel_diff) for r in comp if math.isfinite(r.rel_diff)]
    if not comp:
        return math.nan, math.nan, 0
    return sum(r.status == "match" for r in comp) / len(comp), float(np.median(rels)) if rels else math.nan, len(comp)


def table_scores(targets: Sequence[Any], rows_in: Sequence[Row], rows_out: Sequence[Row | None]) -> list[TableScore]:
    """Per table: in-sample and (where a fold held it out) out-of-sample scores."""
    out = []
    for tb in sorted({t.table for t in targets}, key=_table_key):
        idx = [k for k, t in enumerate(targets) if t.table == tb]
        m_in, med_in, n = score([rows_in[k] for k in idx])
        ro = [rows_out[k] for k in idx]
        m_out, med_out = (math.nan, math.nan)
        if all(r is not None for r in ro):
            m_out, med_out, _ = score([r for r in ro if r is not None])
        out.append(TableScore(tb, n, m_in, med_in, m_out, med_out))
    return out


@dataclass(frozen=True)
class Calibration:
    """The result of :func:`calibrate`."""

    params: tuple[Parameter, ...]
    fit: Fit
    folds: tuple[tuple[tuple[str, ...], Fit], ...]  # (held-out tables, fit on the rest)
    tables: tuple[TableScore, ...]
    in_sample: tuple[float, float, int]  # match rate, median |rel|, comparable numbers
    out_of_sample: tuple[float, float, int]
    evaluations: int
    simulated_runs: int
    cache_hits: int
    wall_s: float


def calibrate(
    scenarios: dict[str, ScenarioSource],
    targets: Sequence[Any],
    params: Sequence[Parameter],
    compare: Compare,
    *,
    fixed: dict[str, Any] | None = None,
    cv: CVMode = "scenario",
    folds: int = 3,
    cache_dir: Path | None = None,
    n_threads: int | None = None,
    progress: Progress | None = None,
    f_scale: float = 0.05,
    max_iterations: int = 25,
) -> Calibration:
    """Fit ``params`` on all ``targets``, cross-validate, and score every table in and out of sample."""
    t0 = time.perf_counter()
    missing = sorted({t.scenario for t in targets} - set(scenarios))
    if missing:
        raise CalibrationError(f"targets refer to scenario(s) not given: {', '.join(missing)}")
    check_not_shadowed(scenarios, {t.scenario for t in targets}, params)
    ev = Evaluator(scenarios, compare, cache_dir, n_threads, progress)
    full = fit(ev, params, targets, fixed=fixed, f_scale=f_scale, max_iterations=max_iterations)
    rows_in = ev.rows([full.values], targets)[0]
    rows_out: list[Any] = [None] * len(targets)
    fold_fits = []
    for train, test in cv_folds(targets, cv, folds):
        tr = [targets[k] for k in train]
        te = [targets[k] for k in test]
        f = fit(ev, params, tr, fixed=fixed, f_scale=f_scale, max_iterations=max_iterations) if params else full
        for k, row in zip(test, ev.rows([f.values], te)[0], strict=True):
            rows_out[k] = row
        fold_fits.append((tuple(sorted({t.table for t in te}, key=_table_key)), f))
    scores = table_scores(targets, rows_in, rows_out)
    oos = score([r for r in rows_out if r is not None]) if fold_fits else (math.nan, math.nan, 0)
    return Calibration(
        tuple(params),
        full,
        tuple(fold_fits),
        tuple(scores),
        score(rows_in),
        oos,
        ev.points,
        ev.runs,
        ev.hits,
        time.perf_counter() - t0,
    )


def check_not_shadowed(scenarios: dict[str, ScenarioSource], names: set[str], params: Sequence[Parameter]) -> None:
    """An overlay sets base values; a key a case sets would not change: refuse to fit it."""
    for name in sorted(names):
        raw = scenarios[name].raw
        for k, case in enumerate(raw.get("cases") or []):
            sets = case.get("set", {}) if isinstance(case, dict) else {}
            for p in params:
                if p.scheme is None and any(s == p.key or p.key.startswith(s + ".") for s in sets):
                    raise CalibrationError(
                        f"--param {p.key}: cases[{k}] of {name} sets it, so an overlay cannot change it there; "
                        "calibrate a key the cases leave alone (or edit the scenario's cases)"
                    )


# --------------------------------------------------------------------------------------------------------------
# helpers for callers: sources, target selection
# --------------------------------------------------------------------------------------------------------------
def load_sources(names: Sequence[str], overlays: Sequence[str] = ()) -> dict[str, ScenarioSource]:
    """Parse every scenario (bundled name or file) with its includes and ``overlays`` merged."""
    from shoal.scenarios.loader import read_raw

    out = {}
    for name in names:
        raw, origin = read_raw(name, overlays)
        out[name] = ScenarioSource(name, raw, origin)
    return out


def _in_range(table: str, lo: str, hi: str) -> bool:
    return _table_key(lo) <= _table_key(table) <= _table_key(hi)


def select_targets(targets: Sequence[Any], tables: str = "", metrics: str = "") -> list[Any]:
    """The targets of the listed tables and metrics.

    ``tables``: comma-separated table numbers (``3.17``), ranges
    (``3.16-3.25``) or chapters (``4``: every table 4.x); empty means all.
    ``metrics``: comma-separated metric names; empty means all.
    """
    want_m = {m.strip() for m in metrics.split(",") if m.strip()}
    known_m = {t.metric for t in targets}
    bad = sorted(want_m - known_m)
    if bad:
        raise CalibrationError(f"--metrics: no published numbers of {', '.join(bad)}; metrics are {', '.join(sorted(known_m))}")
    specs = [s.strip() for s in tables.split(",") if s.strip()]

    def table_ok(tb: str) -> bool:
        if not specs:
            return True
        for s in specs:
            if "-" in s:
                lo, _, hi = s.partition("-")
                if _in_range(tb, lo.strip(), hi.strip()):
                    return True
            elif "." not in s and tb.split(".")[0] == s:
                return True
            elif tb == s:
                return True
        return False

    out = [t for t in targets if table_ok(t.table) and (not want_m or t.metric in want_m)]
    if not out:
        raise CalibrationError(f"--tables {tables!r} --metrics {metrics!r} select no published number")
    return out


def _pct(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{x:.1%}"


def calibration_markdown(c: Calibration, title: str = "") -> str:
    """A report of one calibration: fitted values, folds, per-table scores."""
    lines = [f"# Calibration{': ' + title if title else ''}", ""]
    if c.params:
        lines += ["| parameter | space | fitted |", "| --- | --- | --- |"]
        for p in c.params:
            space = ", ".join(map(str, p.choices)) if p.discrete else f"[{p.low:g}, {p.high:g}]{' log' if p.log else ''}"
            v = c.fit.values.get(p.key)
            lines.append(f"| `{p.key}` | {space} | {v:.4g} |" if isinstance(v, float) else f"| `{p.key}` | {space} | {v!r} |")
    fixed = {k: v for k, v in c.fit.values.items() if k not in {p.key for p in c.params}}
    if fixed:
        lines += ["", "Held fixed: " + ", ".join(f"`{k}` = {v!r}" for k, v in fixed.items())]
    mi, medi, n = c.in_sample
    mo, medo, _ = c.out_of_sample
    lines += [
        "",
        f"In sample {_pct(mi)} of {n} numbers match (median |rel| {_pct(medi)}); out of sample {_pct(mo)} "
        f"(median |rel| {_pct(medo)}). {c.evaluations} points evaluated, {c.simulated_runs} runs simulated, "
        f"{c.cache_hits} scenario run sets from the cache, {c.wall_s:.0f} s.",
    ]
    if c.folds:
        lines += ["", "| held out | fit on the rest | robust cost |", "| --- | --- | ---: |"]
        for held, f in c.folds:
            vals = ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v!r}" for k, v in f.values.items())
            lines.append(f"| {', '.join(held)} | {vals} | {f.cost:.4g} |")
    lines += [
        "",
        "| table | numbers | match in | median \\|rel\\| in | match out | median \\|rel\\| out |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    lines += [
        f"| {s.table} | {s.numbers} | {_pct(s.in_match)} | {_pct(s.in_median)} | {_pct(s.out_match)} | {_pct(s.out_median)} |"
        for s in c.tables
    ]
    return "\n".join(lines) + "\n"

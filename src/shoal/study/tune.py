"""Tune controller gains by batched optimisation over a set of scenarios (``shoal tune``).

A tune searches named scenario keys -- any dotted key, per scheme with
``schemes.ID.KEY``, each in a range ``LO:HI`` (:func:`shoal.study.calibrate.parse_parameter`,
the parser ``shoal calibrate`` uses) -- for the values that minimise one or
more *objectives* over a *scenario set*:

* the scenario set is every bundled scenario or file given, each drawn
  ``draws + held_out`` times from its ``[monte_carlo]`` section with a seed
  (faults, delays, loss, currents, initial states: whatever the section draws,
  plus a fresh seed for each random process the scenario uses); a scenario
  with no ``[monte_carlo]`` section gets :data:`DEFAULT_MONTE_CARLO`
  (perturbed initial positions and headings).  The first ``draws`` draws are
  the tuning set, the others the held-out set, which the search never sees;
* an objective is a weighted sum of metrics shoal computes
  (:data:`METRICS`), each taken as a team value of one component
  (:data:`COMPONENTS`: ``position`` in m, ``heading`` in rad, or one dof),
  aggregated over the samples (draws x cases) of each scheme as a mean, a
  worst case or a CVaR, then averaged over the schemes
  (:class:`Objective`); position and heading are never added in one objective;
* a run that diverges, fails, has an undefined objective value or leaves a
  :class:`Bound` is infeasible, and so is a candidate with any infeasible run.

Every population is evaluated in one call of the sweep's batched engine path
(:func:`shoal.study.sweep.execute_outcomes`: all candidates x all samples x
all schemes), and every evaluated run is kept (:class:`RunCache`), so a rerun
after an interruption replays the (seeded, deterministic) search from the
cache and continues where it stopped.  The search itself is in
:mod:`shoal.study.tune_search`, the files it writes in :mod:`shoal.study.tune_outputs`.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from shoal.errors import ShoalError
from shoal.metrics.definitions import FAULT_METRIC_NAMES, METRIC_NAMES
from shoal.scenarios.loader import apply_overlay, load_raw
from shoal.study.calibrate import (
    CalibrationError,
    Parameter,
    ScenarioSource,
    check_not_shadowed,
    expand_values,
    overlay_from_values,
    parse_parameter,
)
from shoal.study.runner import RunOutcome
from shoal.study.sweep import (
    RunTask,
    SweepError,
    apply_values,
    draw_params,
    draw_seeds,
    execute_outcomes,
    run_seeds,
    scenario_hash,
    seed_keys,
    unknown_key_message,
)

FloatArray = NDArray[np.float64]

#: Metrics an objective or a bound can name (per agent and dof; see docs/scenarios.md, [metrics]); ``saturation``
#: is the share of the run each actuator (surge, sway, yaw as x, y, psi) is commanded past ``fault_model.limits``.
METRICS = (*METRIC_NAMES, *FAULT_METRIC_NAMES, "saturation")
#: Short names of metrics.
ALIASES = {
    "effort": "max_abs_control_effort",
    "control_effort": "max_abs_control_effort",
    "effort_after_fault": "max_abs_control_effort_after_fault",
    "steady_state": "steady_state_error",
    "sse": "steady_state_error",
}
#: Metrics that are times (s).
TIME_METRICS = ("settling_time", "recovery_time")
#: Components of a metric: the team value of one dof (RMS over agents), of the position (RMS over agents and
#: x, y: the number `shoal run` prints as the position group) or of the heading (psi).
COMPONENTS = ("position", "heading", "x", "y", "psi")
#: Which quantity a component measures (terms of one objective must not mix position and heading).
_QUANTITY = {"position": "position", "x": "position", "y": "position", "heading": "heading", "psi": "heading"}
#: The stored columns of every run: each metric's x, y, psi team values and its position value.
STORED = ("x", "y", "psi", "position")

#: The objective without --objective: team steady-state position error (m) plus a small effort term.
DEFAULT_OBJECTIVE = "steady_state_error.position + 0.00001*max_abs_control_effort.position"
#: The draws of a scenario that has no [monte_carlo] section: perturbed initial positions (m) and headings (rad).
DEFAULT_MONTE_CARLO: dict[str, Any] = {"initial_eta": {"distribution": "normal", "std": [0.5, 0.5, 0.05]}}
#: What an infeasible candidate scores in a single-objective search (plus its share of infeasible runs).
PENALTY = 1e9

Aggregate = Literal["mean", "worst", "cvar"]
Split = Literal["tune", "held_out"]


class TuneError(ShoalError, ValueError):
    """A tune request is invalid (bad range, key, objective, bound or budget)."""


class NoFeasibleError(ShoalError, RuntimeError):
    """Every candidate of a search diverged or left a bound (the command exits 3)."""


# --------------------------------------------------------------------------------------------------------------
# objectives and bounds
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Term:
    """``weight * metric.component`` of one run."""

    weight: float
    metric: str
    component: str

    @property
    def text(self) -> str:
        """The term as written."""
        w = "" if self.weight == 1.0 else f"{self.weight:g}*"
        return f"{w}{self.metric}.{self.component}"


@dataclass(frozen=True)
class Objective:
    """A weighted sum of metric components, aggregated over the samples of each scheme, averaged over schemes."""

    terms: tuple[Term, ...]
    aggregate: Aggregate = "mean"
    level: float = 0.9  # of a CVaR: the mean of the worst (1 - level) share of the samples

    @property
    def text(self) -> str:
        """The objective as written (canonical form)."""
        agg = f"cvar{self.level:g}" if self.aggregate == "cvar" else self.aggregate
        return " + ".join(t.text for t in self.terms) + f"@{agg}"

    @property
    def unit(self) -> str:
        """The unit of the first term (m, rad, s, or the effort's)."""
        t = self.terms[0]
        if t.metric in TIME_METRICS:
            return "s"
        if t.metric == "saturation":
            return "share of the run"
        if "effort" in t.metric:
            return "effort"
        return "m" if _QUANTITY[t.component] == "position" else "rad"

    def run_value(self, row: dict[str, Any]) -> float:
        """The weighted sum for one run row (NaN where a term is undefined)."""
        return float(sum(t.weight * _component(row, t.metric, t.component) for t in self.terms))

    def aggregate_values(self, values: FloatArray) -> float:
        """Mean, worst (max) or CVaR of the run values of one scheme."""
        if values.size == 0:
            return math.nan
        if self.aggregate == "mean":
            return float(np.mean(values))
        if self.aggregate == "worst":
            return float(np.max(values))
        k = max(1, math.ceil((1.0 - self.level) * values.size - 1e-9))
        return float(np.mean(np.sort(values)[::-1][:k]))


@dataclass(frozen=True)
class Bound:
    """``metric.component <= limit`` (or ``>=``) in every run; a run outside is infeasible."""

    metric: str
    component: str
    limit: float
    upper: bool = True

    @property
    def text(self) -> str:
        """The bound as written."""
        return f"{self.metric}.{self.component}{'<=' if self.upper else '>='}{self.limit:g}"

    def holds(self, row: dict[str, Any]) -> bool:
        """True when the run's value is defined and inside the bound."""
        v = _component(row, self.metric, self.component)
        return math.isfinite(v) and (v <= self.limit if self.upper else v >= self.limit)


def _component(row: dict[str, Any], metric: str, component: str) -> float:
    comp = {"heading": "psi"}.get(component, component)
    v = row.get(f"{metric}.{comp}")
    return math.nan if v is None else float(v)


def _metric_name(text: str, option: str, whole: str) -> tuple[str, str]:
    name, _, comp = text.strip().partition(".")
    name = ALIASES.get(name.strip(), name.strip())
    comp = comp.strip() or "position"
    if name not in METRICS:
        raise TuneError(
            f"{option} {whole!r}: {name!r} is not a metric shoal computes; use one of {', '.join(METRICS)} "
            "(or effort), with .position, .heading, .x, .y or .psi"
        )
    if comp not in COMPONENTS:
        raise TuneError(f"{option} {whole!r}: component {comp!r} of {name}; use one of {', '.join(COMPONENTS)}")
    return name, comp


def parse_aggregate(text: str, option: str = "--aggregate") -> tuple[Aggregate, float]:
    """``mean``, ``worst`` or ``cvar`` / ``cvar0.9`` / ``cvar:0.9`` (the level, default 0.9)."""
    t = text.strip().lower()
    if t in ("mean", "worst"):
        return t, 0.9  # type: ignore[return-value]
    if t.startswith("cvar"):
        rest = t[4:].lstrip(":") or "0.9"
        try:
            level = float(rest)
        except ValueError:
            level = math.nan
        if not 0.0 < level < 1.0:
            raise TuneError(f"{option} {text!r}: the CVaR level is a number between 0 and 1, e.g. cvar0.9")
        return "cvar", level
    raise TuneError(f"{option} {text!r}: aggregate over the scenario set with mean, worst or cvar0.9")


def parse_objective(text: str, aggregate: str = "mean") -> Objective:
    """Parse ``[W*]METRIC[.COMPONENT] [+ [W*]METRIC[.COMPONENT] ...][@AGGREGATE]``.

    Examples
    --------
    >>> parse_objective("steady_state_error.position + 0.001*effort@cvar0.8").text
    'steady_state_error.position + 0.001*max_abs_control_effort.position@cvar0.8'
    """
    body, sep, agg = text.partition("@")
    agg_kind, level = parse_aggregate(agg if sep else aggregate, "--objective" if sep else "--aggregate")
    terms = []
    for part in body.split("+"):
        if not part.strip():
            raise TuneError(f"--objective {text!r}: an empty term; write e.g. steady_state_error.position + 0.001*effort")
        w_text, star, m_text = part.rpartition("*")
        weight = 1.0
        if star:
            try:
                weight = float(w_text)
            except ValueError:
                raise TuneError(f"--objective {text!r}: {w_text.strip()!r} is not a weight (a number)") from None
            if not math.isfinite(weight) or weight <= 0:
                raise TuneError(f"--objective {text!r}: weights are positive numbers, got {w_text.strip()}")
        name, comp = _metric_name(m_text, "--objective", text)
        terms.append(Term(weight, name, comp))
    quantities = {_QUANTITY[t.component] for t in terms}
    if len(quantities) > 1:
        raise TuneError(
            f"--objective {text!r}: position (m) and heading (rad) are never added in one number; "
            "give them as two --objective options (a Pareto front)"
        )
    return Objective(tuple(terms), agg_kind, level)


def parse_bound(text: str) -> Bound:
    """Parse ``METRIC[.COMPONENT]<=LIMIT`` or ``>=LIMIT``."""
    for op, upper in (("<=", True), (">=", False)):
        if op in text:
            left, _, right = text.partition(op)
            name, comp = _metric_name(left, "--bound", text)
            try:
                limit = float(right)
            except ValueError:
                raise TuneError(f"--bound {text!r}: {right.strip()!r} is not a number") from None
            return Bound(name, comp, limit, upper)
    raise TuneError(f"--bound {text!r}: expected METRIC.COMPONENT<=LIMIT, e.g. max_error.position<=5")


# --------------------------------------------------------------------------------------------------------------
# parameters: ranges of numeric keys, their values in the scenarios
# --------------------------------------------------------------------------------------------------------------
def parse_range(text: str) -> Parameter:
    """Parse ``-p KEY=LO:HI[:log]`` (:func:`shoal.study.calibrate.parse_parameter`, continuous ranges only)."""
    try:
        p = parse_parameter(text)
    except (CalibrationError, SweepError) as exc:
        raise TuneError(str(exc)) from None
    if p.discrete:
        raise TuneError(f"--param {p.key}: tune searches numeric ranges, KEY=LO:HI (e.g. {p.key}=0.5:4)")
    inner = ".".join(p.key.split(".")[2:]) if p.scheme is not None else p.key
    msg = unknown_key_message(inner)
    if msg:
        raise TuneError(f"--param {p.key}: {msg}")
    return p


def _walk(node: Any, parts: Sequence[str]) -> Any:
    for part in parts:
        if isinstance(node, dict):
            if part not in node:
                return None
            node = node[part]
        else:
            node = getattr(node, part, None)
        if node is None:
            return None
    return node


def current_value(source: ScenarioSource, key: str) -> Any:
    """The value of ``key`` the scenario runs with (a per-scheme override first, then the base, then the default)."""
    parts = key.split(".")
    if parts[0] == "schemes":
        sid, parts = parts[1], parts[2:]
        for entry in source.raw.get("schemes") or []:
            if isinstance(entry, dict) and entry.get("id") == sid:
                v = _walk(entry, parts)
                if v is not None:
                    return v
    v = _walk(source.raw, parts)
    if v is not None:
        return v
    return _walk(load_raw(source.raw, source.origin).spec, parts)


def baseline_values(sources: dict[str, ScenarioSource], params: Sequence[Parameter]) -> dict[str, float]:
    """The scenarios' own value of every tuned key (the first scenario's where they differ); not numeric: TuneError."""
    out: dict[str, float] = {}
    for p in params:
        seen = [current_value(src, p.key) for src in sources.values()]
        v = seen[0]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise TuneError(
                f"--param {p.key}: the key is not numeric in {next(iter(sources))} (its value is {v!r}); "
                "tune numeric keys such as controller.lambda1"
            )
        out[p.key] = float(v)
    return out


# --------------------------------------------------------------------------------------------------------------
# the scenario set
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Sample:
    """One draw of one scenario: its seed and the values it sets (drawn keys and per-run seeds)."""

    scenario: str
    draw: int
    split: Split
    seed: int
    values: dict[str, Any]


def with_monte_carlo(raw: dict[str, Any]) -> tuple[dict[str, Any], bool]:
    """``raw`` with :data:`DEFAULT_MONTE_CARLO` where it has no [monte_carlo] section; and whether it was added."""
    if raw.get("monte_carlo"):
        return raw, False
    out = copy.deepcopy(raw)
    out["monte_carlo"] = copy.deepcopy(DEFAULT_MONTE_CARLO)
    return out, True


def scenario_set(
    sources: dict[str, ScenarioSource], params: Sequence[Parameter], draws: int, held_out: int, seed: int
) -> list[Sample]:
    """``draws`` tuning and ``held_out`` held-out samples of every scenario (seeds ``SeedSequence(seed).spawn``)."""
    if draws < 1 or held_out < 1:
        raise TuneError(
            f"--draws and --held-out must be >= 1 (the chosen values are always checked on held-out draws), "
            f"got {draws} and {held_out}"
        )
    if seed < 0:
        raise TuneError(f"--seed must be >= 0, got {seed}")
    keys = {p.key for p in params}
    out: list[Sample] = []
    for name, src in sources.items():
        loaded = load_raw(src.raw, src.origin)
        mc = loaded.spec.monte_carlo
        assert mc is not None
        clash = sorted(keys & set(mc.params))
        if clash:
            raise TuneError(f"--param {clash[0]}: {name} draws this key in [monte_carlo.params]; tune it or draw it, not both")
        reseed = [k for k in seed_keys(loaded) if k not in mc.params] if mc.seeds == "per-run" else []
        for k, s in enumerate(run_seeds(seed, draws + held_out)):
            split: Split = "tune" if k < draws else "held_out"
            out.append(Sample(name, k, split, s, {**draw_params(mc, s), **draw_seeds(reseed, s)}))
    return out


# --------------------------------------------------------------------------------------------------------------
# evaluation: one batched call per population, every run kept
# --------------------------------------------------------------------------------------------------------------
def candidate_key(values: dict[str, float]) -> str:
    """The identity of a candidate: its values, exactly (a rerun of the seeded search asks for the same floats)."""
    return json.dumps({k: float(v) for k, v in sorted(values.items())})


def saturation_share(o: RunOutcome, limits: FloatArray) -> FloatArray:
    """Per agent and actuator (N, 3): the share of the recorded samples at which the commanded body thrust is
    outside ``limits`` ((3, 2): [lo, hi] of surge, sway, yaw)."""
    tau = np.asarray(o.result.tau, dtype=float)
    if tau.ndim != 3 or not tau.shape[0]:
        return np.full((o.result.n_agents, 3), np.nan)
    out = (tau < limits[None, None, :, 0]) | (tau > limits[None, None, :, 1])
    return np.asarray(out.mean(axis=0), dtype=float)


def run_row(o: RunOutcome, limits: FloatArray | None = None) -> dict[str, Any]:
    """The stored numbers of one finished run: status and, per metric, the x, y, psi and position team values
    (``saturation`` too where ``limits`` are given: the mean share over agents)."""
    from shoal.metrics.batched import team_rms_stacked
    from shoal.metrics.definitions import team_rms

    row: dict[str, Any] = {"case": o.case, "scheme": o.scheme, "status": o.result.status, "message": o.result.message}
    if limits is not None and o.ok:
        sat = saturation_share(o, limits)
        x, y, psi = (float(v) for v in np.mean(sat, axis=0))
        row.update({"saturation.x": x, "saturation.y": y, "saturation.psi": psi, "saturation.position": (x + y) / 2})
    for name, per in o.metrics.items():
        v = np.asarray(per, dtype=float)
        x, y, psi = (float(t) for t in team_rms_stacked(v)[:3])
        pos = float(team_rms(v[:, :2], axis=(0, 1)))  # as `shoal run` and the thesis' team tables: agents and x, y
        row.update({f"{name}.x": x, f"{name}.y": y, f"{name}.psi": psi, f"{name}.position": pos})
    return row


@dataclass
class RunCache:
    """Every evaluated run: (candidate key, scenario, draw) -> its run rows (one per case and scheme)."""

    rows: dict[tuple[str, str, int], list[dict[str, Any]]] = field(default_factory=dict)
    new: list[dict[str, Any]] = field(default_factory=list)  # rows not yet written to disk

    def add(self, cand: str, sample: Sample, rows: list[dict[str, Any]]) -> None:
        """Keep the rows of one (candidate, sample)."""
        self.rows[(cand, sample.scenario, sample.draw)] = rows
        self.new += [{"candidate": cand, "scenario": sample.scenario, "draw": sample.draw, **r} for r in rows]

    def load(self, rows: Sequence[dict[str, Any]]) -> None:
        """Fill the cache from stored rows (a resumed tune)."""
        for r in rows:
            key = (str(r["candidate"]), str(r["scenario"]), int(r["draw"]))
            rest = {k: v for k, v in r.items() if k not in ("candidate", "scenario", "draw")}
            self.rows.setdefault(key, []).append(rest)


@dataclass
class TuneProblem:
    """A validated tune: scenarios (with their [monte_carlo]), parameters, objectives, bounds, samples."""

    sources: dict[str, ScenarioSource]
    params: tuple[Parameter, ...]
    objectives: tuple[Objective, ...]
    bounds: tuple[Bound, ...]
    samples: tuple[Sample, ...]
    baseline: dict[str, float]
    defaulted: tuple[str, ...] = ()  # scenarios that got DEFAULT_MONTE_CARLO
    n_threads: int | None = None
    cache: RunCache = field(default_factory=RunCache)
    simulated: int = 0  # (candidate, sample) pairs run
    from_cache: int = 0
    _pairs: dict[str, tuple[tuple[str, str, str], ...]] = field(default_factory=dict)
    limits: dict[str, FloatArray] = field(default_factory=dict)  # per scenario, where saturation is asked for

    @property
    def saturation(self) -> bool:
        """True when an objective or a bound reads the saturation (every signal is recorded then)."""
        names = [t.metric for o in self.objectives for t in o.terms] + [b.metric for b in self.bounds]
        return "saturation" in names

    def fingerprint(self) -> str:
        """Identifies the tune (scenarios, ranges, objectives, bounds, samples): a resumed run must match."""
        blob = {
            "scenarios": {n: scenario_hash(s.raw) for n, s in self.sources.items()},
            "params": [[p.key, p.low, p.high, p.log] for p in self.params],
            "objectives": [o.text for o in self.objectives],
            "bounds": [b.text for b in self.bounds],
            "samples": [[s.scenario, s.draw, s.split, s.seed] for s in self.samples],
        }
        return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()

    def split(self, which: Split) -> list[Sample]:
        """The samples of the tuning or the held-out set."""
        return [s for s in self.samples if s.split == which]

    def _raw(self, name: str, values: dict[str, float]) -> dict[str, Any]:
        src = self.sources[name]
        overlay = overlay_from_values(expand_values(dict(values), [src.raw]))
        return apply_overlay(src.raw, overlay)

    def _pairs_of(self, name: str) -> tuple[tuple[str, str, str], ...]:
        if name not in self._pairs:
            from shoal.study.runner import all_runs

            loaded = load_raw(self.sources[name].raw, self.sources[name].origin)
            self._pairs[name] = tuple((r.case, r.scheme, r.label) for r in all_runs(loaded))
        return self._pairs[name]

    def tasks(self, points: Sequence[dict[str, float]], samples: Sequence[Sample]) -> list[tuple[str, Sample, RunTask]]:
        """The runs not yet in the cache: (candidate key, sample, task) for every point and sample."""
        out: list[tuple[str, Sample, RunTask]] = []
        raws: dict[tuple[str, str], dict[str, Any]] = {}
        for values in points:
            cand = candidate_key(values)
            for s in samples:
                if (cand, s.scenario, s.draw) in self.cache.rows:
                    continue
                if any(c == cand and t.scenario == s.scenario and t.draw == s.draw for c, t, _ in out):
                    continue  # the same point twice in one population
                if (cand, s.scenario) not in raws:
                    raws[(cand, s.scenario)] = self._raw(s.scenario, values)
                raw = raws[(cand, s.scenario)]
                task = RunTask(len(out), s.values, s.seed, raw, self.sources[s.scenario].origin, self._pairs_of(s.scenario))
                out.append((cand, s, task))
        return out

    def evaluate(self, points: Sequence[dict[str, float]], samples: Sequence[Sample]) -> list[list[dict[str, Any]]]:
        """Per point, the run rows of every sample (case x scheme), simulating what the cache lacks in one batch."""
        todo = self.tasks(points, samples)
        if todo:
            outcomes, errors = execute_outcomes([t for _, _, t in todo], self.n_threads, self.saturation)
            for (cand, s, _), outs, errs in zip(todo, outcomes, errors, strict=True):
                rows = [run_row(o, self.limits.get(s.scenario)) for o in outs]
                rows += [{"case": c, "scheme": sc, "status": "error", "message": msg} for c, sc, _, msg, _ in errs]
                self.cache.add(cand, s, rows)
        self.simulated += len(todo)
        self.from_cache += len(points) * len(samples) - len(todo)
        result = []
        for values in points:
            cand = candidate_key(values)
            rows = []
            for s in samples:
                rows += [{"scenario": s.scenario, "draw": s.draw, **r} for r in self.cache.rows[(cand, s.scenario, s.draw)]]
            result.append(rows)
        return result


# --------------------------------------------------------------------------------------------------------------
# scores
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Score:
    """A candidate's objective values on one set, whether it is feasible, and how many runs were not."""

    values: tuple[float, ...]
    per_scheme: dict[str, tuple[float, ...]]
    feasible: bool
    infeasible_runs: int
    runs: int
    reason: str = ""
    #: per scheme: (infeasible runs, runs, first reason)
    by_scheme: dict[str, tuple[int, int, str]] = field(default_factory=dict)

    def scheme_score(self, scheme: str) -> Score:
        """The score of one scheme's runs alone (a per-scheme search)."""
        bad, runs, reason = self.by_scheme[scheme]
        vals = self.per_scheme[scheme]
        return Score(vals, {scheme: vals}, bad == 0 and runs > 0, bad, runs, reason, {scheme: self.by_scheme[scheme]})


def infeasible_reason(row: dict[str, Any], objectives: Sequence[Objective], bounds: Sequence[Bound]) -> str:
    """Why a run is infeasible ('' when it is feasible)."""
    if row.get("status") != "ok":
        return f"{row.get('status')}: {row.get('message') or ''}".strip().rstrip(":")
    for o in objectives:
        if not math.isfinite(o.run_value(row)):
            return f"{o.text} is undefined"
    for b in bounds:
        if not b.holds(row):
            return f"outside {b.text}"
    return ""


def score(rows: Sequence[dict[str, Any]], objectives: Sequence[Objective], bounds: Sequence[Bound]) -> Score:
    """Aggregate the run rows of one candidate on one set."""
    reasons = [infeasible_reason(r, objectives, bounds) for r in rows]
    bad = [x for x in reasons if x]
    ok_rows = [r for r, x in zip(rows, reasons, strict=True) if not x]
    schemes = list(dict.fromkeys(str(r["scheme"]) for r in rows))
    per: dict[str, tuple[float, ...]] = {}
    by: dict[str, tuple[int, int, str]] = {}
    for sc in schemes:
        mine = [r for r in ok_rows if r["scheme"] == sc]
        per[sc] = tuple(o.aggregate_values(np.array([o.run_value(r) for r in mine], dtype=float)) for o in objectives)
        why = [x for r, x in zip(rows, reasons, strict=True) if x and r["scheme"] == sc]
        by[sc] = (len(why), sum(r["scheme"] == sc for r in rows), why[0] if why else "")
    values = tuple(float(np.mean([per[sc][k] for sc in schemes])) if schemes else math.nan for k in range(len(objectives)))
    return Score(values, per, not bad and bool(rows), len(bad), len(rows), bad[0] if bad else "", by)


def scheme_groups(params: Sequence[Parameter]) -> dict[str, list[int]] | None:
    """Parameter indices per scheme when every key is per scheme (``schemes.ID.KEY``) and two or more schemes
    are tuned: the search then runs one optimiser per scheme, in lockstep; else None (one joint search)."""
    groups: dict[str, list[int]] = {}
    for k, p in enumerate(params):
        if p.scheme is None:
            return None
        groups.setdefault(p.scheme, []).append(k)
    return groups if len(groups) > 1 else None


def check_metrics_known(rows: Sequence[dict[str, Any]], objectives: Sequence[Objective], bounds: Sequence[Bound]) -> None:
    """Refuse an objective or bound on a metric no finished run has (a fault metric of a scenario without faults)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return
    for text, metric in [(o.text, t.metric) for o in objectives for t in o.terms] + [(b.text, b.metric) for b in bounds]:
        if not any(f"{metric}.x" in r for r in ok):
            option = "--bound" if any(text == b.text for b in bounds) else "--objective"
            raise TuneError(f"{option} {text!r}: the runs have no {metric} (fault metrics need a fault in the scenario)")


def load_tune_sources(
    names: Sequence[str], overlays: Sequence[str] = (), sets: Sequence[str] = (), schemes: str = ""
) -> tuple[dict[str, ScenarioSource], list[str]]:
    """The scenarios as tuned: includes and ``overlays`` merged, ``--set`` values applied, schemes selected,
    a [monte_carlo] section ensured (:func:`with_monte_carlo`); and the names that got the default one."""
    from shoal.study.calibrate import load_sources
    from shoal.study.sweep import parse_assignment

    values = dict(parse_assignment(s) for s in sets)
    wanted = [s.strip() for s in schemes.split(",") if s.strip()]
    out: dict[str, ScenarioSource] = {}
    defaulted = []
    for name, src in load_sources(names, overlays).items():
        raw, _ = apply_values(src.raw, values, src.origin) if values else (src.raw, [])
        if wanted:
            entries = [e for e in raw.get("schemes") or [{"id": "semi_desired"}] if isinstance(e, dict)]
            ids = [str(e.get("id")) for e in entries]
            missing = [w for w in wanted if w not in ids]
            if missing:
                raise TuneError(f"--schemes: {name} has no scheme {missing[0]!r}; its schemes are {', '.join(ids)}")
            raw = {**raw, "schemes": [e for e in entries if e.get("id") in wanted]}
        raw, added = with_monte_carlo(raw)
        if added:
            defaulted.append(name)
        load_raw(raw, src.origin)  # validate once, naming the scenario
        out[name] = ScenarioSource(name, raw, src.origin)
    return out, defaulted


def make_problem(
    sources: dict[str, ScenarioSource],
    params: Sequence[Parameter],
    objectives: Sequence[Objective],
    bounds: Sequence[Bound] = (),
    *,
    draws: int = 3,
    held_out: int = 3,
    seed: int = 0,
    defaulted: Sequence[str] = (),
    n_threads: int | None = None,
) -> TuneProblem:
    """Validate a tune and draw its scenario set."""
    if not params:
        raise TuneError("--param: give at least one KEY=LO:HI to tune, e.g. -p controller.lambda1=0.5:4")
    keys = [p.key for p in params]
    if len(set(keys)) != len(keys):
        raise TuneError("--param: a key is given twice")
    if not objectives:
        raise TuneError("--objective: give at least one objective")
    try:
        check_not_shadowed(sources, set(sources), params)
    except CalibrationError as exc:
        raise TuneError(str(exc).replace("calibrate a key", "tune a key")) from None
    ids = {str(e.get("id")) for src in sources.values() for e in src.raw.get("schemes") or [{"id": "semi_desired"}]}
    for p in params:
        if p.scheme is not None and p.scheme not in ids:
            raise TuneError(
                f"--param {p.key}: no scenario runs the scheme {p.scheme!r}; the schemes are {', '.join(sorted(ids))}"
            )
    base = baseline_values(sources, params)
    samples = scenario_set(sources, params, draws, held_out, seed)
    prob = TuneProblem(
        sources, tuple(params), tuple(objectives), tuple(bounds), tuple(samples), base, tuple(defaulted), n_threads
    )
    if prob.saturation:
        for name, src in sources.items():
            lim = load_raw(src.raw, src.origin).spec.fault_model.limits
            if lim is None:
                raise TuneError(
                    f"--objective/--bound saturation: {name} has no actuator limits; give fault_model.limits = "
                    "[[lo, hi] surge, [lo, hi] sway, [lo, hi] yaw] (e.g. with --set)"
                )
            prob.limits[name] = np.asarray(lim, dtype=float).reshape(3, 2)
    return prob

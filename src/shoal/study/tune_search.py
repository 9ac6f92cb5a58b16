"""The search of ``shoal tune``: CMA-ES, differential evolution or NSGA-II over the unit cube of the ranges.

Every generation's population is scored in one batched evaluation
(:meth:`shoal.study.tune.TuneProblem.evaluate`); the searches are seeded, so
a rerun asks for the same candidates and finds them in the run cache (resume).
Single objective: infeasible candidates score :data:`~shoal.study.tune.PENALTY`
plus their share of infeasible runs; NSGA-II (``pymoo``) takes the number of
infeasible runs as its constraint.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from shoal.study.calibrate import Parameter
from shoal.study.tune import (
    PENALTY,
    NoFeasibleError,
    Score,
    TuneError,
    TuneProblem,
    check_metrics_known,
    scheme_groups,
    score,
)

FloatArray = NDArray[np.float64]
Method = Literal["auto", "cma", "de", "nsga2"]
#: progress(generation, generations, best objective values so far, message)
Progress = Callable[[int, int, tuple[float, ...] | None, str], None]

#: Default budget: 8 candidates x 6 generations (a two-gain tune of a bundled scenario in about a minute on 2 cores).
DEFAULT_POPULATION = 8
DEFAULT_GENERATIONS = 6


@dataclass(frozen=True)
class Candidate:
    """One evaluated candidate: where the search put it, its values and its score on the tuning set."""

    generation: int
    index: int
    values: dict[str, float]
    score: Score


@dataclass
class SearchResult:
    """Every candidate, the chosen one, the Pareto front (several objectives), and timings."""

    method: str
    candidates: list[Candidate]
    chosen: Candidate
    front: list[int] = field(default_factory=list)  # indices into candidates
    generations: int = 0
    eval_s: list[float] = field(default_factory=list)  # wall seconds of each population's evaluation
    wall_s: float = 0.0
    per_scheme: bool = False  # one optimiser per scheme (every key per scheme), the chosen values combined
    unsolved: list[str] = field(default_factory=list)  # schemes with no feasible candidate (their own values kept)


def values_of(params: Sequence[Parameter], u: FloatArray) -> dict[str, float]:
    """The parameter values of a point of the unit cube."""
    return {p.key: float(p.from_unit(float(x))) for p, x in zip(params, u, strict=True)}


def unit_of(params: Sequence[Parameter], values: dict[str, float]) -> FloatArray:
    """The point of the unit cube of ``values`` (clipped into the ranges)."""
    return np.array([min(max(p.to_unit(values[p.key]), 0.0), 1.0) for p in params], dtype=float)


def scalar_cost(s: Score) -> float:
    """A single objective for CMA-ES / DE: the value, or the penalty plus the share of infeasible runs."""
    if s.feasible and math.isfinite(s.values[0]):
        return s.values[0]
    return PENALTY * (1.0 + s.infeasible_runs / max(s.runs, 1))


class _Loop:
    """Scores populations on the tuning set and records every candidate per generation."""

    def __init__(self, problem: TuneProblem, generations: int, progress: Progress | None) -> None:
        self.problem = problem
        self.samples = problem.split("tune")
        self.generations = generations
        self.progress = progress
        self.candidates: list[Candidate] = []
        self.eval_s: list[float] = []
        self.gen = 0
        self.after_generation: Callable[[], None] | None = None

    def scores(self, U: FloatArray) -> list[Score]:
        points = [values_of(self.problem.params, u) for u in np.atleast_2d(U)]
        t0 = time.perf_counter()
        rows = self.problem.evaluate(points, self.samples)
        self.eval_s.append(time.perf_counter() - t0)
        if self.gen == 0:
            check_metrics_known([r for rs in rows for r in rs], self.problem.objectives, self.problem.bounds)
        out = [score(r, self.problem.objectives, self.problem.bounds) for r in rows]
        for k, (v, s) in enumerate(zip(points, out, strict=True)):
            self.candidates.append(Candidate(self.gen, k, v, s))
        feas = [c.score.values for c in self.candidates if c.score.feasible]
        best = min(feas) if feas and len(self.problem.objectives) == 1 else None
        self.gen += 1
        if self.after_generation is not None:
            self.after_generation()
        if self.progress is not None:
            self.progress(self.gen, self.generations, best, f"{len(points)} candidates{self._scheme_bests()}")
        return out

    def _scheme_bests(self) -> str:
        """Each scheme's best feasible value so far (its own runs), for the progress line."""
        if len(self.problem.objectives) != 1 or not self.candidates:
            return ""
        parts = []
        for sc in self.candidates[-1].score.per_scheme:
            vals = [x.values[0] for c in self.candidates if (x := c.score.scheme_score(sc)).feasible]
            parts.append(f"{sc} {min(vals):.4g}" if vals else f"{sc} none feasible")
        return "; best per scheme: " + ", ".join(parts)


def _cma(loop: _Loop, n: int, population: int, generations: int, seed: int, x0: FloatArray) -> None:
    import cma

    opts = {"bounds": [0.0, 1.0], "popsize": population, "seed": seed + 1, "verbose": -9, "maxiter": generations}
    # pycma fails on one bounded dimension: a second, ignored coordinate keeps it in its tested range
    start = [*x0, *([0.5] * (2 - n))]
    es = cma.CMAEvolutionStrategy(start, 0.3, opts)
    es.inject([start], force=True)  # the scenario's own values are a member of the first population
    while loop.gen < generations:
        X = np.array(es.ask(), dtype=float)
        es.tell(list(X), [scalar_cost(s) for s in loop.scores(X[:, :n])])


def _cma_per_scheme(
    loop: _Loop, groups: dict[str, list[int]], population: int, generations: int, seed: int, x0: FloatArray
) -> None:
    """One CMA-ES per scheme over that scheme's keys, in lockstep: each generation's joint population (member k of
    every scheme's population) runs as one batch, and each optimiser is told its own scheme's scores."""
    import cma

    n = sum(len(ix) for ix in groups.values())
    ess = {}
    for j, (sc, ix) in enumerate(groups.items()):
        opts = {"bounds": [0.0, 1.0], "popsize": population, "seed": seed + 1 + j, "verbose": -9, "maxiter": generations}
        start = [*x0[ix], *([0.5] * (2 - len(ix)))]
        ess[sc] = cma.CMAEvolutionStrategy(start, 0.3, opts)
        ess[sc].inject([start], force=True)
    while loop.gen < generations:
        asked = {sc: np.array(es.ask(), dtype=float) for sc, es in ess.items()}
        U = np.zeros((population, n))
        for sc, ix in groups.items():
            U[:, ix] = asked[sc][:, : len(ix)]
        scores = loop.scores(U)
        for sc, es in ess.items():
            es.tell(list(asked[sc]), [scalar_cost(x.scheme_score(sc)) for x in scores])


def _de(loop: _Loop, n: int, population: int, generations: int, seed: int, x0: FloatArray) -> None:
    from scipy.optimize import differential_evolution

    def f(X: FloatArray) -> FloatArray:  # X: (n, S), the whole population at once
        return np.array([scalar_cost(s) for s in loop.scores(X.T)], dtype=float)

    # scipy's popsize is a multiplier of the dimension (and scipy keeps at least 5 members)
    differential_evolution(
        f,
        [(0.0, 1.0)] * n,
        popsize=max(1, math.ceil(population / n)),
        maxiter=max(generations - 1, 0),
        rng=np.random.default_rng(seed),
        x0=x0,
        vectorized=True,
        updating="deferred",
        polish=False,
        tol=0.0,
        init="latinhypercube",
    )


def _nsga2(loop: _Loop, n: int, population: int, generations: int, seed: int, x0: FloatArray) -> None:
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem
    from pymoo.optimize import minimize

    m = len(loop.problem.objectives)

    class _P(Problem):
        def __init__(self) -> None:
            super().__init__(n_var=n, n_obj=m, n_ieq_constr=1, xl=0.0, xu=1.0)

        def _evaluate(self, X: FloatArray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
            ss = loop.scores(X)
            out["F"] = np.array([[v if s.feasible and math.isfinite(v) else PENALTY for v in s.values] for s in ss])
            out["G"] = np.array([[float(s.infeasible_runs) if not s.feasible else -1.0] for s in ss])

    minimize(_P(), NSGA2(pop_size=population), ("n_gen", generations), seed=seed, verbose=False)


SEARCHES = {"cma": _cma, "de": _de, "nsga2": _nsga2}


def pick_method(method: str, n_objectives: int) -> str:
    """The search of ``--method`` (``auto``: CMA-ES for one objective, NSGA-II for several)."""
    if method not in ("auto", *SEARCHES):
        raise TuneError(f"--method {method!r}: use auto, cma, de or nsga2")
    if method == "auto":
        return "cma" if n_objectives == 1 else "nsga2"
    if n_objectives > 1 and method != "nsga2":
        raise TuneError(f"--method {method}: {method} optimises one objective; several --objective need nsga2 (or auto)")
    return method


def pareto_front(points: Sequence[tuple[float, ...]]) -> list[int]:
    """Indices of the points no other point dominates (minimisation)."""
    P = np.asarray(points, dtype=float)
    keep = []
    for i in range(len(P)):
        dominated = np.any(np.all(P <= P[i], axis=1) & np.any(P < P[i], axis=1))
        if not dominated:
            keep.append(i)
    return keep


def knee(points: Sequence[tuple[float, ...]]) -> int:
    """The front point nearest the ideal point, each objective scaled to [0, 1] over the front."""
    P = np.asarray(points, dtype=float)
    lo, hi = P.min(axis=0), P.max(axis=0)
    Z = (P - lo) / np.where(hi > lo, hi - lo, 1.0)
    return int(np.argmin(np.linalg.norm(Z, axis=1)))


def search(
    problem: TuneProblem,
    *,
    method: str = "auto",
    population: int = DEFAULT_POPULATION,
    generations: int = DEFAULT_GENERATIONS,
    seed: int = 0,
    progress: Progress | None = None,
    after_generation: Callable[[_Loop], None] | None = None,
) -> SearchResult:
    """Run the search; raises :class:`NoFeasibleError` when no candidate is feasible.

    The first population also holds the scenarios' own values (clipped into
    the ranges) where the search takes a starting point (CMA-ES, DE).
    """
    if population < 2 or generations < 1:
        raise TuneError(f"--population must be >= 2 and --generations >= 1, got {population} and {generations}")
    kind = pick_method(method, len(problem.objectives))
    n = len(problem.params)
    t0 = time.perf_counter()
    loop = _Loop(problem, generations, progress)
    if after_generation is not None:
        loop.after_generation = lambda: after_generation(loop)
    x0 = unit_of(problem.params, problem.baseline)
    groups = scheme_groups(problem.params) if kind == "cma" else None
    if groups is not None:
        _cma_per_scheme(loop, groups, population, generations, seed, x0)
        return _choose_per_scheme(problem, loop, groups, kind, t0)
    SEARCHES[kind](loop, n, population, generations, seed, x0)
    cands = loop.candidates
    feasible = [i for i, c in enumerate(cands) if c.score.feasible]
    if not feasible:
        raise _no_feasible(problem, cands)
    front: list[int] = []
    if len(problem.objectives) == 1:
        best = min(feasible, key=lambda i: cands[i].score.values[0])
    else:
        pts = [cands[i].score.values for i in feasible]
        front = [feasible[j] for j in pareto_front(pts)]
        best = front[knee([cands[i].score.values for i in front])]
    return SearchResult(kind, cands, cands[best], front, loop.gen, loop.eval_s, time.perf_counter() - t0)


def _no_feasible(problem: TuneProblem, cands: Sequence[Candidate], scheme: str = "") -> NoFeasibleError:
    first = next((c.score.reason for c in cands if c.score.reason), "")
    what = f" for the scheme {scheme}" if scheme else ""
    return NoFeasibleError(
        f"none of the {len(cands)} candidates was feasible{what} (every one had a run that diverged, failed or left a "
        f"bound; first: {first}); narrow the ranges (--param KEY=LO:HI) around the scenario's own values "
        f"({', '.join(f'{k} = {v:g}' for k, v in problem.baseline.items())})"
    )


def _choose_per_scheme(problem: TuneProblem, loop: _Loop, groups: dict[str, list[int]], kind: str, t0: float) -> SearchResult:
    """Each scheme's best feasible values, combined into one candidate scored on the tuning set (appended last)."""
    cands = loop.candidates
    values = dict(problem.baseline)
    unsolved = []
    for sc, ix in groups.items():
        ok = [c for c in cands if c.score.scheme_score(sc).feasible]
        if not ok:
            unsolved.append(sc)
            continue
        best = min(ok, key=lambda c: c.score.scheme_score(sc).values[0])
        values.update({problem.params[i].key: best.values[problem.params[i].key] for i in ix})
    if len(unsolved) == len(groups):
        raise _no_feasible(problem, cands)
    rows = problem.evaluate([values], loop.samples)[0]
    chosen = Candidate(loop.gen, 0, values, score(rows, problem.objectives, problem.bounds))
    cands.append(chosen)
    res = SearchResult(kind, cands, chosen, [], loop.gen, loop.eval_s, time.perf_counter() - t0, True, unsolved)
    return res

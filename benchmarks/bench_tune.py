"""`shoal tune`'s evaluation of a population against the bare batched engine on the same runs.

Scenario: the bundled ``thesis/4.3.2`` (six agents, three FTC schemes, LOE faults at 20 s) at
``simulation.t_final`` (default 40 s), tuning ``controller.lambda1`` and ``controller.lambda2``;
its scenario set is the tune's default (no ``[monte_carlo]`` section: perturbed initial
states), ``--draws`` tuning draws.  A population is ``--population`` candidates, so one
evaluation is population x draws x schemes runs.

It prints, from one run of this script, for ``--repeat`` fresh populations (interleaved,
best of each kept; the machine may be shared):

(a) the bare :func:`shoal.sim.batch.simulate_batch` on the same problems (built beforehand:
    each candidate's overlay applied, loaded, built, the draws' initial states set), with the
    signals the metrics read, as the sweep calls it;
(b) :meth:`shoal.study.tune.TuneProblem.evaluate` of the population, what the search calls:
    overlays, loading and building every candidate, the batched engine, the metrics, the run
    rows (``shoal sweep``'s engine path, :func:`shoal.study.sweep.execute_outcomes`);

and the ratio (b)/(a) (target: at most 1.5), with the CPU model.  The first population is
evaluated once untimed (kernels loaded from numba's cache, or compiled).

Usage::

    PYTHONPATH=src python benchmarks/bench_tune.py [--population 8] [--draws 3] [--t-final 40] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from bench_common import cpu_model

from shoal.metrics.definitions import signals_used
from shoal.sim.batch import simulate_batch
from shoal.study.sweep import _prepare
from shoal.study.tune import DEFAULT_OBJECTIVE, RunCache, load_tune_sources, make_problem, parse_objective, parse_range


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--population", type=int, default=8)
    ap.add_argument("--draws", type=int, default=3)
    ap.add_argument("--t-final", type=float, default=40.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    sources, defaulted = load_tune_sources(["thesis/4.3.2"], sets=[f"simulation.t_final={args.t_final}"])
    params = [parse_range("controller.lambda1=1:3"), parse_range("controller.lambda2=1.5:4")]
    prob = make_problem(
        sources, params, [parse_objective(DEFAULT_OBJECTIVE)], draws=args.draws, held_out=1, seed=1, defaulted=defaulted
    )
    samples = prob.split("tune")
    rng = np.random.default_rng(7)

    def population() -> list[dict[str, float]]:
        return [{p.key: p.from_unit(float(u)) for p, u in zip(params, rng.random(len(params)), strict=True)}
                for _ in range(args.population)]  # fmt: skip

    t0 = time.perf_counter()
    prob.evaluate(population(), samples)
    print(f"warm-up population: {time.perf_counter() - t0:.1f} s (kernels loaded or compiled)")
    best_pop, best_bare = np.inf, np.inf
    n_runs = 0
    for _ in range(args.repeat):
        pts = population()
        # (a) the bare engine on the same problems, prepared beforehand
        tasks = [t for _, _, t in prob.tasks(pts, samples)]
        runs = [r for p in _prepare(tasks) for r in p.runs]
        n_runs = len(runs)
        first = runs[0]
        signals = list(dict.fromkeys(s for r in runs for s in signals_used(r.metrics)))
        t0 = time.perf_counter()
        simulate_batch([r.problem for r in runs], first.integrator, first.record_every, first.divergence_threshold,
                       signals=signals)  # fmt: skip
        best_bare = min(best_bare, time.perf_counter() - t0)
        # (b) the tune's evaluation of the population, end to end
        prob.cache = RunCache()
        t0 = time.perf_counter()
        prob.evaluate(pts, samples)
        best_pop = min(best_pop, time.perf_counter() - t0)
    print(f"CPU: {cpu_model()} ({os.cpu_count()} cores)")
    print(
        f"population of {args.population} candidates x {args.draws} draws x 3 schemes = {n_runs} runs "
        f"(thesis/4.3.2, t_final {args.t_final:g} s, best of {args.repeat})"
    )
    print(f"(a) bare simulate_batch:        {best_bare:8.3f} s")
    print(f"(b) tune population evaluation: {best_pop:8.3f} s")
    print(f"ratio (b)/(a): {best_pop / best_bare:.2f} (target <= 1.5)")


if __name__ == "__main__":
    main()
